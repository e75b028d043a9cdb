// The probe handle (Arduino Nano): a debounced push button sends each press as a burst of
// Manchester-coded OOK frames through a 433 MHz transmitter module; the LED shows the burst.
// Between presses the ATmega328P sleeps in power-down; a change on the button wakes it.
// Wiring: button D2 to GND (internal pull-up), transmitter DATA on D12, LED on D13.
// All logic is in firmware/common (host-tested); this file only binds it to pins and timers.
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>

#include "handle_logic.h"
#include "ook.h"
#include "protocol.h"

const uint8_t kButtonPin = 2;
const uint8_t kTxPin = 12;
const uint8_t kLedPin = 13;
const uint8_t kHandleId = 0;  // give each handle of a bench its own id

trig::HandleController g_handle(kHandleId);
trig::ManchesterEncoder g_encoder;
volatile uint8_t* g_tx_port;
uint8_t g_tx_mask;
volatile bool g_copy_done = false;

// Timer 2 in CTC mode, prescaler 32: 16 MHz / 32 / 250 = 2 kHz, one half-bit per interrupt.
void start_timer() {
  TCCR2A = _BV(WGM21);
  TCCR2B = _BV(CS21) | _BV(CS20);
  OCR2A = 249;
  TCNT2 = 0;
  TIFR2 = _BV(OCF2A);
  TIMSK2 = _BV(OCIE2A);
}

ISR(TIMER2_COMPA_vect) {
  uint8_t level;
  bool more = g_encoder.next(&level);
  if (level) {
    *g_tx_port |= g_tx_mask;
  } else {
    *g_tx_port &= static_cast<uint8_t>(~g_tx_mask);
  }
  if (!more) {
    TIMSK2 = 0;
    g_copy_done = true;
  }
}

// The button's pin change (PCINT18 on D2) only wakes the CPU; loop() reads the pin.
ISR(PCINT2_vect) {}

// Power down until the button changes. Timer 0 (millis) is stopped meanwhile: the time
// asleep does not count, which the debouncer does not need. The pin is checked with
// interrupts off and `sei` is followed by `sleep` at once (the AVR runs the instruction after
// `sei` before any interrupt), so a press that comes just before sleeping is never missed.
void power_down_until_button() {
  PCMSK2 = _BV(PCINT18);
  PCIFR = _BV(PCIF2);
  PCICR = _BV(PCIE2);
  uint8_t timer0 = TIMSK0;
  TIMSK0 = 0;
  set_sleep_mode(SLEEP_MODE_PWR_DOWN);
  cli();
  if (digitalRead(kButtonPin) == HIGH) {  // still released
    sleep_enable();
    sleep_bod_disable();
    sei();
    sleep_cpu();
    sleep_disable();
  }
  sei();
  PCICR = 0;
  TIMSK0 = timer0;
}

void setup() {
  ADCSRA = 0;  // the ADC is not used: off, also while asleep
  pinMode(kButtonPin, INPUT_PULLUP);
  pinMode(kTxPin, OUTPUT);
  digitalWrite(kTxPin, LOW);
  pinMode(kLedPin, OUTPUT);
  g_tx_port = portOutputRegister(digitalPinToPort(kTxPin));
  g_tx_mask = digitalPinToBitMask(kTxPin);
}

void loop() {
  uint32_t now = millis();
  g_handle.update(now, digitalRead(kButtonPin) == LOW);
  if (g_copy_done) {
    g_copy_done = false;
    g_handle.copy_done(now);
  }
  uint8_t frame[trig::kFrameBytes];
  if (g_handle.next_copy(now, frame)) {
    g_encoder.begin(frame);
    start_timer();
  }
  digitalWrite(kLedPin, g_handle.led_on(now) ? HIGH : LOW);
  if (!g_encoder.busy() && g_handle.idle(now)) power_down_until_button();
}
