/*
 * trigger_rig: the whole wireless trigger on simavr, with no hardware.
 *
 * Loads the handle's and the receiver's compiled firmware (ATmega328P, 16 MHz) into two
 * simulated AVRs stepped in lockstep by cycle count, wires the handle's transmitter pin (D12)
 * to the receiver's RF input pin (D11) through a channel that can add noise, stretch and jitter
 * the pulses as a cheap receiver module does, hit copies with noise bursts and destroy chosen
 * copies, presses the handle's button (D2, with contact bounce) on a schedule, and bridges the
 * receiver's UART to a pseudo-terminal whose path it prints as the first stdout line:
 *
 *     pty /dev/pts/N
 *
 * Read it with `probescan trigger monitor --port /dev/pts/N`.
 *
 * Usage: trigger_rig HANDLE.elf RECEIVER.elf [--presses N] [--interval-ms MS] [--hold-ms MS]
 *        [--noise P] [--stretch-us US] [--jitter-us US] [--burst-copy K]... [--drop-copy K]...
 *        [--seed S] [--fast] [--wait-stdin] [--verbose]
 *
 *   --presses N      button presses (default 5), the first 300 ms after the start
 *   --interval-ms    time between presses (default 400)
 *   --hold-ms        how long each press holds the button (default 60)
 *   --noise P        probability per 50 us that the idle channel shows a random pulse
 *                    (a receiver module's AGC noise; default 0)
 *   --stretch-us US  every carrier pulse arrives US longer (its falling edge later), as a
 *                    superregenerative module's output does (default 0)
 *   --jitter-us US   every edge arrives a random 0..US later (default 0)
 *   --burst-copy K   a burst of noise (random pulses of 50-300 us, 1-3 ms long) at a random
 *                    moment of radio copy K of every press (repeatable)
 *   --drop-copy K    replace radio copy K (0, 1, ...) of every press by noise (repeatable)
 *   --seed S         noise seed (default 1)
 *   --fast           run as fast as possible instead of paced to the wall clock
 *   --wait-stdin     wait for a line on stdin before powering the boards up (so a reader
 *                    can open the pty first: opening flushes what was queued), and after the
 *                    presses wait for end of stdin before closing the pty
 *   --verbose        report presses, copies and LED changes on stderr
 *
 * Exit status 0, or 1 on bad arguments, unreadable firmware or a crashed AVR.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>

#define F_CPU 16000000ULL
#define CYCLES_PER_US (F_CPU / 1000000ULL)

static struct {
  int presses, interval_ms, hold_ms, fast, wait_stdin, verbose;
  double noise;
  unsigned seed;
  uint32_t drop_mask, burst_mask;
  int stretch_us, jitter_us;
} opt = {5, 400, 60, 0, 0, 0, 0.0, 1, 0, 0, 0, 0};

/* The receiver module's output: the transmitter's edges, each delayed (stretch, jitter), in
   order. */
#define EDGE_QUEUE 64
static struct {
  uint64_t at_us;
  int level;
} g_edges[EDGE_QUEUE];
static int g_edge_head, g_edge_count, g_module_level;
static uint64_t g_last_edge_at_us;
static uint64_t g_burst_from_us, g_burst_to_us; /* a noise burst in the current copy */

static int g_pty_master = -1;
static int g_tx_level = 0;          /* the handle's transmitter pin */
static uint64_t g_tx_last_edge_us;  /* for copy detection */
static uint64_t g_copy_start_us;
static int g_copy_index = -1;       /* copy of the current press on the air, -1 idle */
static int g_in_copy = 0;

static uint64_t rng_state;
static double rnd(void) {
  rng_state ^= rng_state << 13;
  rng_state ^= rng_state >> 7;
  rng_state ^= rng_state << 17;
  return (double)(rng_state >> 11) / 9007199254740992.0;
}

static uint64_t now_us(const avr_t* avr) { return avr->cycle / CYCLES_PER_US; }

/* simavr's own messages go to stderr (stdout carries the pty line only), errors only. */
static void logger(avr_t* avr, const int level, const char* format, va_list ap) {
  (void)avr;
  if (level <= LOG_ERROR || opt.verbose) vfprintf(stderr, format, ap);
}

static avr_t* load(const char* path) {
  /* The firmware record's size depends on the library's ELF_SYMBOLS: leave room. */
  elf_firmware_t* fw = calloc(1, sizeof(elf_firmware_t) + 256);
  if (!fw || elf_read_firmware(path, fw) != 0) {
    fprintf(stderr, "trigger_rig: cannot read firmware %s\n", path);
    return NULL;
  }
  strcpy(fw->mmcu, "atmega328p");
  fw->frequency = (uint32_t)F_CPU;
  avr_t* avr = avr_make_mcu_by_name(fw->mmcu);
  if (!avr) {
    fprintf(stderr, "trigger_rig: simavr has no atmega328p\n");
    return NULL;
  }
  avr_init(avr);
  avr_load_firmware(avr, fw);
  avr->frequency = (uint32_t)F_CPU;
  return avr;
}

static avr_t* g_handle_avr;

/* A sleeping AVR's time passes in simulated cycles only (simavr's default sleeps in wall
   time). */
static void sleep_in_simulated_time(avr_t* avr, avr_cycle_count_t how_long) {
  (void)avr;
  (void)how_long;
}

static void queue_edge(uint64_t t, int level) {
  uint64_t at = t + (uint64_t)(level ? 0 : opt.stretch_us) +
                (opt.jitter_us > 0 ? (uint64_t)(rnd() * (opt.jitter_us + 1)) : 0);
  if (at < g_last_edge_at_us) at = g_last_edge_at_us; /* edges keep their order */
  g_last_edge_at_us = at;
  if (g_edge_count < EDGE_QUEUE) {
    int k = (g_edge_head + g_edge_count) % EDGE_QUEUE;
    g_edges[k].at_us = at;
    g_edges[k].level = level;
    ++g_edge_count;
  }
}

static void on_tx_pin(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)param;
  uint64_t t = now_us(g_handle_avr);
  value = value ? 1 : 0;
  if (value == (uint32_t)g_tx_level) return;
  if (value && !g_in_copy) {  /* a rising edge after a quiet spell starts a copy */
    /* every press is sent as 3 copies: count them modulo 3 (bursts may follow back to back) */
    g_copy_index = (t - g_copy_start_us > 100000 || g_copy_index < 0) ? 0 : (g_copy_index + 1) % 3;
    g_copy_start_us = t;
    g_in_copy = 1;
    g_burst_from_us = g_burst_to_us = 0;
    if ((opt.burst_mask >> g_copy_index) & 1) { /* somewhere in the copy's 80 ms */
      g_burst_from_us = t + (uint64_t)(rnd() * 76000);
      g_burst_to_us = g_burst_from_us + 1000 + (uint64_t)(rnd() * 2000);
    }
    if (opt.verbose) fprintf(stderr, "trigger_rig: %.3f s copy %d on air\n", t / 1e6, g_copy_index);
  }
  g_tx_level = (int)value;
  g_tx_last_edge_us = t;
  queue_edge(t, (int)value);
}

static void on_led(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  if (opt.verbose) {
    fprintf(stderr, "trigger_rig: %.3f s %s LED %s\n", now_us(g_handle_avr) / 1e6,
            (const char*)param, value ? "on" : "off");
  }
}

/* The receiver's camera trigger output (D8): rising edges counted, widths kept. */
static int g_trigger_level, g_trigger_pulses;
static uint64_t g_trigger_rise_us, g_trigger_width_min_us = UINT64_MAX, g_trigger_width_max_us;
static avr_t* g_receiver_avr;
static void on_trigger_out(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)param;
  int level = value ? 1 : 0;
  uint64_t t = now_us(g_receiver_avr);
  if (level && !g_trigger_level) {
    ++g_trigger_pulses;
    g_trigger_rise_us = t;
    if (opt.verbose) fprintf(stderr, "trigger_rig: %.3f s trigger out\n", t / 1e6);
  } else if (!level && g_trigger_level) {
    uint64_t w = t - g_trigger_rise_us;
    if (w < g_trigger_width_min_us) g_trigger_width_min_us = w;
    if (w > g_trigger_width_max_us) g_trigger_width_max_us = w;
  }
  g_trigger_level = level;
}

static void on_uart_byte(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)param;
  uint8_t byte = (uint8_t)value;
  if (g_pty_master >= 0 && write(g_pty_master, &byte, 1) != 1 && opt.verbose) {
    fprintf(stderr, "trigger_rig: pty write failed: %s\n", strerror(errno));
  }
}

static int open_pty(void) {
  int master, slave;
  char name[256];
  if (openpty(&master, &slave, name, NULL, NULL) != 0) {
    perror("trigger_rig: openpty");
    return -1;
  }
  struct termios tio;
  tcgetattr(slave, &tio);
  cfmakeraw(&tio);
  tcsetattr(slave, TCSANOW, &tio);
  /* The slave stays open here too, so the master never sees a hang-up between readers. */
  g_pty_master = master;
  printf("pty %s\n", name);
  fflush(stdout);
  return 0;
}

static void sleep_until_wall(uint64_t sim_us, const struct timespec* t0) {
  struct timespec now;
  clock_gettime(CLOCK_MONOTONIC, &now);
  int64_t wall_us = (now.tv_sec - t0->tv_sec) * 1000000LL + (now.tv_nsec - t0->tv_nsec) / 1000;
  if ((int64_t)sim_us > wall_us + 2000) usleep((useconds_t)(sim_us - wall_us));
}

static int usage(void) {
  fprintf(stderr,
          "usage: trigger_rig HANDLE.elf RECEIVER.elf [--presses N] [--interval-ms MS] "
          "[--hold-ms MS] [--noise P] [--stretch-us US] [--jitter-us US] [--burst-copy K]... "
          "[--drop-copy K]... [--seed S] [--fast] [--wait-stdin] [--verbose]\n");
  return 1;
}

int main(int argc, char** argv) {
  if (argc < 3) return usage();
  for (int i = 3; i < argc; ++i) {
    const char* a = argv[i];
    const char* v = i + 1 < argc ? argv[i + 1] : NULL;
    if (!strcmp(a, "--fast")) opt.fast = 1;
    else if (!strcmp(a, "--wait-stdin")) opt.wait_stdin = 1;
    else if (!strcmp(a, "--verbose")) opt.verbose = 1;
    else if (v && !strcmp(a, "--presses")) opt.presses = atoi(argv[++i]);
    else if (v && !strcmp(a, "--interval-ms")) opt.interval_ms = atoi(argv[++i]);
    else if (v && !strcmp(a, "--hold-ms")) opt.hold_ms = atoi(argv[++i]);
    else if (v && !strcmp(a, "--noise")) opt.noise = atof(argv[++i]);
    else if (v && !strcmp(a, "--seed")) opt.seed = (unsigned)atoi(argv[++i]);
    else if (v && !strcmp(a, "--drop-copy")) opt.drop_mask |= 1u << (atoi(argv[++i]) & 31);
    else if (v && !strcmp(a, "--burst-copy")) opt.burst_mask |= 1u << (atoi(argv[++i]) & 31);
    else if (v && !strcmp(a, "--stretch-us")) opt.stretch_us = atoi(argv[++i]);
    else if (v && !strcmp(a, "--jitter-us")) opt.jitter_us = atoi(argv[++i]);
    else return usage();
  }
  if (opt.presses < 0 || opt.interval_ms < opt.hold_ms + 40 || opt.hold_ms < 30 ||
      opt.stretch_us < 0 || opt.stretch_us > 400 || opt.jitter_us < 0 || opt.jitter_us > 200) {
    fprintf(stderr, "trigger_rig: need presses >= 0, hold-ms >= 30, interval-ms >= hold-ms + 40, "
                    "stretch-us 0-400, jitter-us 0-200\n");
    return 1;
  }
  rng_state = 0x9E3779B97F4A7C15ULL ^ opt.seed;
  avr_global_logger_set(logger);

  avr_t* handle = load(argv[1]);
  avr_t* receiver = load(argv[2]);
  if (!handle || !receiver) return 1;
  g_handle_avr = handle;
  g_receiver_avr = receiver;
  handle->sleep = receiver->sleep = sleep_in_simulated_time;

  avr_irq_t* tx_pin = avr_io_getirq(handle, AVR_IOCTL_IOPORT_GETIRQ('B'), 4);    /* D12 */
  avr_irq_t* button = avr_io_getirq(handle, AVR_IOCTL_IOPORT_GETIRQ('D'), 2);    /* D2 */
  avr_irq_t* rx_pin = avr_io_getirq(receiver, AVR_IOCTL_IOPORT_GETIRQ('B'), 3);  /* D11 */
  avr_irq_register_notify(tx_pin, on_tx_pin, NULL);
  avr_irq_register_notify(avr_io_getirq(handle, AVR_IOCTL_IOPORT_GETIRQ('B'), 5), on_led,
                          "handle");
  avr_irq_register_notify(avr_io_getirq(receiver, AVR_IOCTL_IOPORT_GETIRQ('B'), 5), on_led,
                          "receiver");
  avr_irq_register_notify(avr_io_getirq(receiver, AVR_IOCTL_IOPORT_GETIRQ('B'), 0),
                          on_trigger_out, NULL); /* D8 */
  uint32_t flags = 0;
  avr_ioctl(receiver, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~AVR_UART_FLAG_STDIO;
  avr_ioctl(receiver, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_irq_register_notify(avr_io_getirq(receiver, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          on_uart_byte, NULL);
  avr_raise_irq(button, 1); /* released: the pin is pulled up */
  avr_raise_irq(rx_pin, 0);

  if (open_pty() != 0) return 1;
  if (opt.wait_stdin) {
    char line[64];
    if (!fgets(line, sizeof line, stdin)) return 0;
  }

  const uint64_t first_press_us = 300000;
  const uint64_t end_us = first_press_us + (uint64_t)opt.presses * opt.interval_ms * 1000 + 500000;
  struct timespec t0;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  int button_level = 1, rx_level = 0, noise_left = 0, noise_level = 0;
  int burst_left = 0, burst_level = 0;
  avr_cycle_count_t asleep_cycles = 0, last_handle_cycle = 0;
  uint64_t next_sample_us = 0, next_pace_us = 0;
  avr_cycle_count_t irq_off[2] = {0, 0}, irq_off_max[2] = {0, 0};
  int irq_seen[2] = {0, 0};
  int last_reported_press = -1;

  for (;;) {
    avr_t* avr = handle->cycle <= receiver->cycle ? handle : receiver;
    int state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) {
      fprintf(stderr, "trigger_rig: the %s AVR stopped (state %d) at %.3f s\n",
              avr == handle ? "handle" : "receiver", state, now_us(avr) / 1e6);
      return 1;
    }
    /* The longest stretch with interrupts off bounds how late a timer tick can be served
       (counted once init() has enabled them: the C start-up runs with them off). */
    int who = avr == handle ? 0 : 1;
    if (who == 0) {  /* the handle's time asleep (power-down between presses) */
      if (handle->state == cpu_Sleeping) asleep_cycles += handle->cycle - last_handle_cycle;
      last_handle_cycle = handle->cycle;
    }
    if (avr->sreg[S_I]) irq_seen[who] = 1;
    if (!avr->sreg[S_I]) {
      if (!irq_off[who] && irq_seen[who]) irq_off[who] = avr->cycle;
    } else if (irq_off[who]) {
      if (avr->cycle - irq_off[who] > irq_off_max[who]) irq_off_max[who] = avr->cycle - irq_off[who];
      irq_off[who] = 0;
    }
    uint64_t t = now_us(handle) < now_us(receiver) ? now_us(handle) : now_us(receiver);
    if (t >= end_us) break;

    /* The button: each press closes at its time with 2 ms of bounce, opens hold_ms later
       with 2 ms of bounce. */
    int level = 1;
    if (t >= first_press_us) {
      uint64_t k = (t - first_press_us) / ((uint64_t)opt.interval_ms * 1000);
      uint64_t in = (t - first_press_us) % ((uint64_t)opt.interval_ms * 1000);
      uint64_t hold = (uint64_t)opt.hold_ms * 1000;
      if ((int)k < opt.presses) {
        if (in < 2000) level = (in / 300) % 2;            /* closing bounce */
        else if (in < hold) level = 0;
        else if (in < hold + 2000) level = !((in / 300) % 2); /* opening bounce */
        if (opt.verbose && in < hold && (int)k != last_reported_press) {
          last_reported_press = (int)k;
          fprintf(stderr, "trigger_rig: %.3f s press %d\n", t / 1e6, (int)k + 1);
        }
      }
    }
    if (level != button_level) {
      button_level = level;
      avr_raise_irq(button, (uint32_t)level);
    }

    /* The channel, updated every 50 us of the slower AVR and at every transmitter edge. */
    if (g_in_copy && !g_tx_level && t - g_tx_last_edge_us > 4000) g_in_copy = 0;
    while (g_edge_count > 0 && g_edges[g_edge_head].at_us <= t) {
      g_module_level = g_edges[g_edge_head].level;
      g_edge_head = (g_edge_head + 1) % EDGE_QUEUE;
      --g_edge_count;
    }
    int out = g_module_level;
    if (t >= next_sample_us) {
      next_sample_us = t + 50;
      if (noise_left > 0) {
        --noise_left;
      } else if (!g_in_copy && opt.noise > 0 && rnd() < opt.noise) {
        noise_left = 1 + (int)(rnd() * 10);
        noise_level = 1;
      } else {
        noise_level = 0;
      }
      if (g_in_copy && g_copy_index >= 0 && (opt.drop_mask >> g_copy_index) & 1) {
        noise_level = rnd() < 0.5; /* a destroyed copy: random half-bits */
        noise_left = 0;
      }
      if (t >= g_burst_from_us && t < g_burst_to_us) {
        if (burst_left > 0) {
          --burst_left;
        } else {
          burst_level = !burst_level; /* pulses of 1-6 samples: 50-300 us */
          burst_left = (int)(rnd() * 6);
        }
      }
    }
    if (g_in_copy && g_copy_index >= 0 && (opt.drop_mask >> g_copy_index) & 1) out = noise_level;
    else if (t >= g_burst_from_us && t < g_burst_to_us) out = burst_level;
    else out = out | noise_level;
    if (out != rx_level) {
      rx_level = out;
      avr_raise_irq(rx_pin, (uint32_t)out);
    }
    if (!opt.fast && t >= next_pace_us) {
      next_pace_us = t + 5000;
      sleep_until_wall(t, &t0);
    }
  }
  /* Budgets: one timer period, 8000 cycles (handle, 2 kHz) and 800 (receiver, 20 kHz). */
  fprintf(stderr,
          "trigger_rig: done, %d presses; longest interrupts-off stretch: handle %llu cycles "
          "(budget 8000), receiver %llu cycles (budget 800); handle asleep %.1f %% of %.3f s\n",
          opt.presses, (unsigned long long)irq_off_max[0], (unsigned long long)irq_off_max[1],
          100.0 * (double)asleep_cycles / (double)handle->cycle, handle->cycle / 1e6 / 16.0);
  fprintf(stderr, "trigger_rig: trigger out: %d pulses of %llu-%llu us\n", g_trigger_pulses,
          (unsigned long long)(g_trigger_pulses ? g_trigger_width_min_us : 0),
          (unsigned long long)g_trigger_width_max_us);
  if (opt.wait_stdin) {
    char line[64];
    while (fgets(line, sizeof line, stdin)) {
    }
  }
  close(g_pty_master);
  return 0;
}
