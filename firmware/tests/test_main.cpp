// Host unit tests of the trigger firmware's logic (firmware/common), with a tiny runner.
// Usage: test_trigger PATH/TO/test_vectors.json   (exit status 0 when every check passes)
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "handle_logic.h"
#include "mini_json.h"
#include "ook.h"
#include "protocol.h"
#include "receiver_logic.h"

namespace {

struct TestCase {
  const char* name;
  std::function<void()> body;
};
std::vector<TestCase>& registry() {
  static std::vector<TestCase> tests;
  return tests;
}
struct Register {
  Register(const char* name, std::function<void()> body) { registry().push_back({name, body}); }
};
int g_failures = 0;
int g_checks = 0;
const char* g_current = "";

#define TEST(name)                            \
  void test_##name();                         \
  Register register_##name(#name, test_##name); \
  void test_##name()

#define CHECK(cond)                                                                    \
  do {                                                                                 \
    ++g_checks;                                                                        \
    if (!(cond)) {                                                                     \
      ++g_failures;                                                                    \
      std::fprintf(stderr, "FAIL %s: %s:%d: %s\n", g_current, __FILE__, __LINE__, #cond); \
    }                                                                                  \
  } while (0)

#define CHECK_EQ(a, b)                                                                    \
  do {                                                                                    \
    ++g_checks;                                                                           \
    auto va = (a);                                                                        \
    auto vb = (b);                                                                        \
    if (!(va == vb)) {                                                                    \
      ++g_failures;                                                                       \
      std::ostringstream os;                                                              \
      os << va << " != " << vb;                                                           \
      std::fprintf(stderr, "FAIL %s: %s:%d: %s == %s (%s)\n", g_current, __FILE__, __LINE__, \
                   #a, #b, os.str().c_str());                                             \
    }                                                                                     \
  } while (0)

mini_json::Value g_vectors;

std::vector<uint8_t> hex_bytes(const std::string& text) {
  std::vector<uint8_t> out;
  std::istringstream in(text);
  std::string token;
  while (in >> token) out.push_back(static_cast<uint8_t>(std::stoul(token, nullptr, 16)));
  return out;
}

// The samples the receiver's timer would read from a clean link: idle low, the frame's
// half-bits at kSamplesPerHalfBit samples each, idle low.
void append_frame_samples(const uint8_t bytes[trig::kFrameBytes], std::vector<uint8_t>* out,
                          int samples_per_half_bit = trig::kSamplesPerHalfBit) {
  trig::ManchesterEncoder enc;
  enc.begin(bytes);
  uint8_t level;
  while (enc.next(&level)) out->insert(out->end(), samples_per_half_bit, level);
}

std::vector<std::vector<uint8_t>> decode_all(const std::vector<uint8_t>& samples) {
  trig::OokDecoder dec;
  std::vector<std::vector<uint8_t>> frames;
  for (uint8_t s : samples) {
    if (dec.feed(s)) frames.emplace_back(dec.bytes(), dec.bytes() + trig::kFrameBytes);
  }
  return frames;
}

std::vector<uint8_t> frame_bytes(uint8_t handle, uint16_t seq, uint8_t copy) {
  trig::Frame f = {trig::kTypePress, handle, seq, copy};
  std::vector<uint8_t> out(trig::kFrameBytes);
  trig::pack_frame(f, out.data());
  return out;
}

TEST(crc8_matches_the_vectors) {
  const auto& crc = g_vectors["crc8"];
  CHECK_EQ(crc["poly"].string, std::string("07"));
  for (const auto& v : crc["vectors"].array) {
    auto data = hex_bytes(v["data"].string);
    CHECK_EQ(static_cast<int>(trig::crc8(data.data(), data.size())),
             static_cast<int>(hex_bytes(v["crc"].string).at(0)));
  }
}

TEST(radio_constants_match_the_vectors) {
  const auto& r = g_vectors["radio"];
  CHECK_EQ(r["half_bit_us"].integer(), static_cast<long long>(trig::kHalfBitUs));
  CHECK_EQ(r["bit_rate_bps"].integer(), 1000000LL / (2 * trig::kHalfBitUs));
  CHECK_EQ(r["preamble_bits"].integer(), static_cast<long long>(trig::kPreambleBits));
  CHECK_EQ(static_cast<long long>(std::stoul(r["sync_word"].string, nullptr, 16)),
           static_cast<long long>(trig::kSyncWord));
  CHECK_EQ(r["frame_bytes"].integer(), static_cast<long long>(trig::kFrameBytes));
  CHECK_EQ(r["copies"].integer(), static_cast<long long>(trig::kCopies));
  CHECK_EQ(r["copy_gap_ms"].integer(), static_cast<long long>(trig::kCopyGapMs));
  CHECK_EQ(r["protocol_version"].integer(), static_cast<long long>(trig::kProtocolVersion));
  CHECK_EQ(g_vectors["serial"]["baud"].integer(), 115200LL);
}

TEST(frames_pack_and_unpack_as_the_vectors_say) {
  for (const auto& v : g_vectors["frames"].array) {
    auto expected = hex_bytes(v["bytes"].string);
    auto packed = frame_bytes(static_cast<uint8_t>(v["handle"].integer()),
                              static_cast<uint16_t>(v["seq"].integer()),
                              static_cast<uint8_t>(v["copy"].integer()));
    CHECK(packed == expected);
    trig::Frame f;
    CHECK_EQ(static_cast<int>(trig::unpack_frame(expected.data(), &f)),
             static_cast<int>(trig::kFrameOk));
    CHECK_EQ(static_cast<long long>(f.handle), v["handle"].integer());
    CHECK_EQ(static_cast<long long>(f.seq), v["seq"].integer());
    CHECK_EQ(static_cast<long long>(f.copy), v["copy"].integer());
    CHECK_EQ(static_cast<long long>(f.type), v["type"].integer());
    CHECK_EQ(static_cast<long long>(expected[0] >> 4), v["version"].integer());
  }
}

TEST(the_encoder_sends_the_vectors_half_bits) {
  const auto& v = g_vectors["frames"].array.at(0);
  auto bytes = hex_bytes(v["bytes"].string);
  trig::ManchesterEncoder enc;
  CHECK(!enc.busy());
  enc.begin(bytes.data());
  std::string sent;
  uint8_t level;
  while (enc.next(&level)) sent += static_cast<char>('0' + level);
  CHECK_EQ(sent, v["half_bits"].string);
  CHECK_EQ(sent.size(), static_cast<size_t>(trig::kFrameHalfBits));
  CHECK(!enc.busy());
  CHECK(!enc.next(&level));
  CHECK_EQ(static_cast<int>(level), 0);  // carrier off after the frame
}

TEST(bad_frames_are_rejected_with_their_reason) {
  for (const auto& v : g_vectors["bad_frames"].array) {
    auto bytes = hex_bytes(v["bytes"].string);
    trig::Frame f;
    trig::FrameStatus status = trig::unpack_frame(bytes.data(), &f);
    const std::string& error = v["error"].string;
    int expected = error == "crc" ? trig::kFrameBadCrc
                   : error == "version" ? trig::kFrameBadVersion
                   : error == "type" ? trig::kFrameBadType
                                     : -1;
    CHECK_EQ(static_cast<int>(status), expected);
  }
}

TEST(every_single_bit_error_fails_the_crc) {
  auto good = frame_bytes(9, 4242, 1);
  for (size_t bit = 0; bit < 8 * good.size(); ++bit) {
    auto bad = good;
    bad[bit / 8] ^= static_cast<uint8_t>(0x80 >> (bit % 8));
    trig::Frame f;
    CHECK(trig::unpack_frame(bad.data(), &f) == trig::kFrameBadCrc);
  }
}

TEST(serial_lines_are_formatted_as_the_vectors_say) {
  char buf[trig::kMaxLine + 1];
  for (const auto& v : g_vectors["serial"]["lines"].array) {
    size_t n;
    if (v["sentence"].string == "TRG") {
      n = trig::format_trigger_line(buf, sizeof buf, static_cast<uint16_t>(v["seq"].integer()),
                                    static_cast<uint8_t>(v["handle"].integer()),
                                    static_cast<uint8_t>(v["copy"].integer()),
                                    static_cast<uint32_t>(v["rx_ms"].number));
    } else {
      n = trig::format_hello_line(buf, sizeof buf, v["name"].string.c_str(),
                                  v["firmware_version"].string.c_str(),
                                  static_cast<uint8_t>(v["protocol"].integer()));
    }
    CHECK_EQ(std::string(buf, n), v["line"].string);
    CHECK_EQ(std::strlen(buf), n);
  }
}

TEST(a_line_that_does_not_fit_is_not_written) {
  char buf[12];
  CHECK_EQ(trig::format_trigger_line(buf, sizeof buf, 1, 0, 0, 1234), static_cast<size_t>(0));
  CHECK_EQ(buf[0], '\0');
  char exact[21];  // "$TRG,1,0,0,1234*74\r\n" is 20 bytes plus NUL
  CHECK_EQ(trig::format_trigger_line(exact, sizeof exact, 1, 0, 0, 1234), static_cast<size_t>(20));
  CHECK_EQ(trig::format_trigger_line(exact, 20, 1, 0, 0, 1234), static_cast<size_t>(0));
}

TEST(the_decoder_reads_a_clean_frame) {
  for (const auto& v : g_vectors["frames"].array) {
    auto bytes = hex_bytes(v["bytes"].string);
    std::vector<uint8_t> samples(200, 0);
    append_frame_samples(bytes.data(), &samples);
    samples.insert(samples.end(), 200, 0);
    auto frames = decode_all(samples);
    CHECK_EQ(frames.size(), static_cast<size_t>(1));
    if (!frames.empty()) CHECK(frames[0] == bytes);
  }
}

TEST(the_decoder_tolerates_slow_fast_and_distorted_timing) {
  auto bytes = frame_bytes(1, 77, 0);
  for (int per_half : {8, 10, 12}) {  // -20 %, 0, +20 % clock error
    std::vector<uint8_t> samples(50, 0);
    append_frame_samples(bytes.data(), &samples, per_half);
    samples.insert(samples.end(), 50, 0);
    auto frames = decode_all(samples);
    CHECK_EQ(frames.size(), static_cast<size_t>(1));
  }
  // Cheap receivers stretch the carrier pulses: every high run one sample (50 us) longer.
  std::vector<uint8_t> clean(50, 0);
  append_frame_samples(bytes.data(), &clean);
  clean.insert(clean.end(), 50, 0);
  std::vector<uint8_t> stretched = clean;
  for (size_t i = 1; i < clean.size(); ++i) {
    if (clean[i - 1] == 1 && clean[i] == 0) stretched[i] = 1;
  }
  auto frames = decode_all(stretched);
  CHECK_EQ(frames.size(), static_cast<size_t>(1));
  if (!frames.empty()) CHECK(frames[0] == bytes);
}

// A cheap receiver module's output: every carrier pulse `stretch` samples longer (its gaps
// as much shorter), each edge moved by a random -jitter..+jitter samples, as superregenerative
// modules do at a few metres.
std::vector<uint8_t> distort(const std::vector<uint8_t>& clean, int stretch, int jitter,
                             std::mt19937* rng) {
  std::vector<int> edges;  // sample index of each level change, rising and falling in turn
  for (size_t i = 1; i < clean.size(); ++i) {
    if (clean[i] != clean[i - 1]) {
      int move = clean[i] ? 0 : stretch;  // a falling edge comes later
      if (jitter) move += static_cast<int>((*rng)() % (2 * jitter + 1)) - jitter;
      edges.push_back(static_cast<int>(i) + move);
    }
  }
  std::vector<uint8_t> out(clean.size(), clean.empty() ? 0 : clean[0]);
  uint8_t level = out.empty() ? 0 : out[0];
  size_t e = 0, last = 0;
  for (size_t i = 0; i < out.size(); ++i) {
    while (e < edges.size() && edges[e] <= static_cast<int>(i)) {
      level ^= 1;
      ++e;
    }
    out[i] = level;
    last = i;
  }
  (void)last;
  return out;
}

// Bursts of receiver noise (random pulses of 1-6 samples) of 1-3 ms.
void add_burst(std::vector<uint8_t>* samples, size_t at, std::mt19937* rng) {
  size_t len = 20 + (*rng)() % 41;
  uint8_t level = 1;
  for (size_t i = at; i < at + len && i < samples->size();) {
    size_t run = 1 + (*rng)() % 6;
    for (size_t k = 0; k < run && i < samples->size(); ++k, ++i) (*samples)[i] = level;
    level ^= 1;
  }
}

TEST(the_decoder_measures_and_corrects_pulse_stretching) {
  std::mt19937 rng(5);
  // (stretch in samples of 50 us, samples per half-bit, jitter) -> frames read of 10:
  // up to 150 us either way with 50 us of jitter on every edge, all; 200 us, 9 in 10 (a press
  // is sent 3 times); 100 us with the clock 10 % slow or fast, all
  struct Case {
    int stretch, per_half, jitter, at_least;
  };
  std::vector<Case> cases;
  for (int stretch = -3; stretch <= 3; ++stretch) cases.push_back({stretch, 10, 1, 10});
  for (int stretch : {-4, 4}) cases.push_back({stretch, 10, 1, 9});
  for (int stretch : {-2, 2}) {
    for (int per_half : {9, 11}) cases.push_back({stretch, per_half, 0, 10});
  }
  for (const Case& c : cases) {
    int read = 0;
    for (int trial = 0; trial < 10; ++trial) {
      auto bytes = frame_bytes(1, static_cast<uint16_t>(100 + trial), 0);
      std::vector<uint8_t> clean(60, 0);
      append_frame_samples(bytes.data(), &clean, c.per_half);
      clean.insert(clean.end(), 60, 0);
      auto frames = decode_all(distort(clean, c.stretch, c.jitter, &rng));
      read += frames.size() == 1 && frames[0] == bytes;
    }
    CHECK(read >= c.at_least);
  }
  // the stretch is measured afresh at each preamble: a stretched frame, then a clean one
  auto a = frame_bytes(1, 1, 0), b = frame_bytes(1, 2, 0);
  std::vector<uint8_t> first(60, 0), second;
  append_frame_samples(a.data(), &first);
  first.insert(first.end(), 160, 0);
  first = distort(first, 3, 0, &rng);
  append_frame_samples(b.data(), &second);
  second.insert(second.end(), 60, 0);
  first.insert(first.end(), second.begin(), second.end());
  auto frames = decode_all(first);
  CHECK_EQ(frames.size(), static_cast<size_t>(2));
}

TEST(noise_bursts_cost_at_most_the_copy_they_hit) {
  std::mt19937 rng(13);
  int heard = 0, wrong = 0;
  const int kPresses = 30;
  for (int k = 0; k < kPresses; ++k) {
    // three copies 8 ms apart, stretched by 150 us with 50 us of jitter; a 1-3 ms burst
    // lands in the noise before, in a gap, or inside one copy
    std::vector<uint8_t> samples(100, 0);
    std::vector<size_t> starts;
    for (uint8_t copy = 0; copy < trig::kCopies; ++copy) {
      auto bytes = frame_bytes(2, static_cast<uint16_t>(k + 1), copy);
      starts.push_back(samples.size());
      append_frame_samples(bytes.data(), &samples);
      samples.insert(samples.end(), 160, 0);
    }
    samples = distort(samples, 3, 1, &rng);
    int hit = static_cast<int>(rng() % 4);  // copy 0-2, or 3: the gap before copy 0
    size_t at = hit < 3 ? starts[hit] + 200 + rng() % 1200 : 10;
    add_burst(&samples, at, &rng);
    trig::ReceiverController rx;
    trig::OokDecoder dec;
    char line[trig::kMaxLine + 1];
    int lines = 0;
    for (size_t i = 0; i < samples.size(); ++i) {
      if (dec.feed(samples[i])) {
        size_t n = rx.on_frame(dec.bytes(), static_cast<uint32_t>(i / 20), line, sizeof line);
        if (n) {
          ++lines;
          std::string prefix = "$TRG," + std::to_string(k + 1) + ",2,";
          if (std::string(line, n).rfind(prefix, 0) != 0) ++wrong;
        }
      }
    }
    heard += lines == 1;
  }
  CHECK_EQ(heard, kPresses);
  CHECK_EQ(wrong, 0);
}

TEST(the_decoder_ignores_one_sample_spikes) {
  auto bytes = frame_bytes(2, 1000, 2);
  std::vector<uint8_t> samples(50, 0);
  append_frame_samples(bytes.data(), &samples);
  samples.insert(samples.end(), 50, 0);
  std::mt19937 rng(7);
  for (size_t i = 60; i + 60 < samples.size(); i += 40 + rng() % 20) {
    samples[i] ^= 1;  // isolated: the majority filter removes it
  }
  auto frames = decode_all(samples);
  CHECK_EQ(frames.size(), static_cast<size_t>(1));
  if (!frames.empty()) CHECK(frames[0] == bytes);
}

TEST(the_decoder_finds_frames_in_noise_and_never_passes_a_bad_one) {
  std::mt19937 rng(11);
  int good = 0, passed_bad = 0;
  std::vector<uint8_t> samples;
  const int kFrames = 40;
  for (int k = 0; k < kFrames; ++k) {
    // Receiver noise before each frame: random runs of 1-20 samples for 20-80 ms.
    size_t noise = 400 + rng() % 1200;
    uint8_t level = 0;
    while (noise) {
      size_t run = 1 + rng() % 20;
      if (run > noise) run = noise;
      samples.insert(samples.end(), run, level);
      level ^= 1;
      noise -= run;
    }
    auto bytes = frame_bytes(3, static_cast<uint16_t>(k + 1), 0);
    append_frame_samples(bytes.data(), &samples);
  }
  samples.insert(samples.end(), 50, 0);
  for (const auto& f : decode_all(samples)) {
    trig::Frame frame;
    if (trig::unpack_frame(f.data(), &frame) == trig::kFrameOk) {
      ++good;
      if (frame.handle != 3 || frame.seq < 1 || frame.seq > kFrames) ++passed_bad;
    }
  }
  CHECK_EQ(good, kFrames);
  CHECK_EQ(passed_bad, 0);
  // Pure noise for 10 s of samples: nothing survives sync + CRC.
  std::vector<uint8_t> noise_only;
  for (int i = 0; i < 200000; ++i) noise_only.push_back(static_cast<uint8_t>(rng() & 1));
  int accepted = 0;
  for (const auto& f : decode_all(noise_only)) {
    trig::Frame frame;
    if (trig::unpack_frame(f.data(), &frame) == trig::kFrameOk) ++accepted;
  }
  CHECK_EQ(accepted, 0);
}

TEST(the_decoder_drops_a_frame_cut_by_a_dropout_and_reads_the_next) {
  auto bytes = frame_bytes(0, 5, 0);
  auto next = frame_bytes(0, 5, 1);
  std::vector<uint8_t> samples(50, 0);
  size_t start = samples.size();
  append_frame_samples(bytes.data(), &samples);
  std::fill(samples.begin() + start + 500, samples.begin() + start + 560, 0);  // 3 ms fade
  samples.insert(samples.end(), 160, 0);  // the 8 ms gap
  append_frame_samples(next.data(), &samples);
  samples.insert(samples.end(), 50, 0);
  auto frames = decode_all(samples);
  CHECK_EQ(frames.size(), static_cast<size_t>(1));
  if (!frames.empty()) CHECK(frames[0] == next);
}

TEST(debouncing_ignores_bounce_and_reports_one_press) {
  trig::Debouncer d(20);
  uint32_t t = 0;
  int presses = 0;
  for (; t < 100; ++t) presses += d.update(t, false);
  // 5 ms of contact bounce, then closed for 100 ms.
  for (; t < 105; ++t) presses += d.update(t, (t % 2) == 0);
  for (; t < 205; ++t) presses += d.update(t, true);
  CHECK_EQ(presses, 1);
  CHECK(d.pressed());
  for (; t < 210; ++t) presses += d.update(t, (t % 2) == 1);  // release bounce
  for (; t < 300; ++t) presses += d.update(t, false);
  CHECK(!d.pressed());
  // A 10 ms glitch is not a press.
  for (; t < 310; ++t) presses += d.update(t, true);
  for (; t < 400; ++t) presses += d.update(t, false);
  CHECK_EQ(presses, 1);
  for (; t < 450; ++t) presses += d.update(t, true);
  CHECK_EQ(presses, 2);
}

// Runs a handle for `ms` milliseconds with the button held by `closed(t)`; every copy takes
// the encoder's air time. Returns the frames sent with their start times.
struct Sent {
  uint32_t ms;
  std::vector<uint8_t> bytes;
};
std::vector<Sent> run_handle(trig::HandleController* h, uint32_t ms,
                             const std::function<bool(uint32_t)>& closed,
                             std::vector<bool>* led = nullptr) {
  const uint32_t air_ms = trig::kFrameHalfBits * trig::kHalfBitUs / 1000;
  std::vector<Sent> sent;
  uint32_t busy_until = 0;
  bool sending = false;
  for (uint32_t t = 0; t < ms; ++t) {
    h->update(t, closed(t));
    if (sending && t >= busy_until) {
      h->copy_done(t);
      sending = false;
    }
    uint8_t out[trig::kFrameBytes];
    if (h->next_copy(t, out)) {
      sent.push_back({t, std::vector<uint8_t>(out, out + trig::kFrameBytes)});
      sending = true;
      busy_until = t + air_ms;
    }
    if (led) led->push_back(h->led_on(t));
  }
  return sent;
}

TEST(a_press_is_sent_as_three_copies_with_gaps) {
  trig::HandleController h(7);
  std::vector<bool> led;
  auto sent = run_handle(&h, 600, [](uint32_t t) { return t >= 50 && t < 150; }, &led);
  CHECK_EQ(sent.size(), static_cast<size_t>(trig::kCopies));
  const uint32_t air_ms = trig::kFrameHalfBits * trig::kHalfBitUs / 1000;
  for (size_t k = 0; k < sent.size(); ++k) {
    trig::Frame f;
    CHECK(trig::unpack_frame(sent[k].bytes.data(), &f) == trig::kFrameOk);
    CHECK_EQ(static_cast<int>(f.handle), 7);
    CHECK_EQ(static_cast<int>(f.seq), 1);
    CHECK_EQ(static_cast<size_t>(f.copy), k);
    if (k) CHECK(sent[k].ms - sent[k - 1].ms >= air_ms + trig::kCopyGapMs);
  }
  CHECK(sent[0].ms >= 50 + trig::kDebounceMs && sent[0].ms <= 50 + trig::kDebounceMs + 1);
  CHECK(!led[60]);
  CHECK(led[sent[0].ms]);
  CHECK(led[sent[2].ms + air_ms + trig::kLedHoldMs - 1]);
  CHECK(!led[599]);
  CHECK_EQ(static_cast<int>(h.seq()), 1);
}

TEST(presses_during_a_burst_are_queued_not_lost) {
  trig::HandleController h(1);
  // Three presses 60 ms apart: each burst lasts ~136 ms.
  auto sent = run_handle(&h, 1500, [](uint32_t t) {
    return (t >= 10 && t < 40) || (t >= 70 && t < 100) || (t >= 130 && t < 160);
  });
  CHECK_EQ(sent.size(), static_cast<size_t>(3 * trig::kCopies));
  for (size_t k = 0; k < sent.size(); ++k) {
    trig::Frame f;
    trig::unpack_frame(sent[k].bytes.data(), &f);
    CHECK_EQ(static_cast<size_t>(f.seq), 1 + k / trig::kCopies);
    CHECK_EQ(static_cast<size_t>(f.copy), k % trig::kCopies);
  }
  CHECK_EQ(static_cast<int>(h.pending()), 0);
}

TEST(the_receiver_reports_each_press_once) {
  trig::ReceiverController rx;
  char line[trig::kMaxLine + 1];
  std::vector<std::string> lines;
  auto feed = [&](uint8_t handle, uint16_t seq, uint8_t copy, uint32_t ms) {
    auto b = frame_bytes(handle, seq, copy);
    size_t n = rx.on_frame(b.data(), ms, line, sizeof line);
    if (n) lines.emplace_back(line, n);
  };
  feed(0, 1, 0, 1000);
  feed(0, 1, 1, 1048);
  feed(0, 1, 2, 1096);
  feed(0, 2, 1, 1500);  // first copy lost: reported from the second
  feed(0, 2, 2, 1548);
  feed(5, 2, 0, 1550);  // another handle with the same seq is another press
  feed(0, 2, 0, 1600);  // late copy of handle 0's press 2: still a duplicate
  feed(0, 1, 0, 5000);  // handle rebooted long after: seq 1 again is a new press
  auto bad = frame_bytes(0, 3, 0);
  bad[2] ^= 0x40;
  CHECK_EQ(rx.on_frame(bad.data(), 6000, line, sizeof line), static_cast<size_t>(0));
  CHECK_EQ(lines.size(), static_cast<size_t>(4));
  if (lines.size() == 4) {
    CHECK_EQ(lines[0], std::string("$TRG,1,0,0,1000*71\r\n"));
    CHECK(lines[1].rfind("$TRG,2,0,1,1500*", 0) == 0);
    CHECK(lines[2].rfind("$TRG,2,5,0,1550*", 0) == 0);
    CHECK(lines[3].rfind("$TRG,1,0,0,5000*", 0) == 0);
  }
  CHECK_EQ(static_cast<int>(rx.counts().presses), 4);
  CHECK_EQ(static_cast<int>(rx.counts().duplicates), 4);
  CHECK_EQ(static_cast<int>(rx.counts().bad_frames), 1);
}

TEST(duplicate_filter_handles_wrap_and_many_handles) {
  trig::DuplicateFilter f(500);
  CHECK(f.accept(1, 65535, 0));
  CHECK(!f.accept(1, 65535, 100));
  CHECK(f.accept(1, 0, 200));  // the wrap is a new press
  for (uint8_t h = 10; h < 16; ++h) CHECK(f.accept(h, 9, 300));  // more handles than slots
  CHECK(f.accept(10, 10, 400));
  CHECK(!f.accept(10, 10, 450));
  CHECK(f.accept(0, 1, 0xFFFFFF00u));  // millis() about to wrap
  CHECK(!f.accept(0, 1, 0x00000010u));
}

// Handle -> encoder -> channel -> decoder -> receiver, in 50 us steps, with copies destroyed.
TEST(the_whole_chain_delivers_every_press_once_through_a_lossy_channel) {
  trig::HandleController handle(4);
  trig::ManchesterEncoder enc;
  trig::OokDecoder dec;
  trig::ReceiverController rx;
  std::mt19937 rng(3);
  std::vector<std::string> lines;
  char line[trig::kMaxLine + 1];
  const int kPresses = 12;
  uint8_t level = 0;
  bool sending = false;
  int copy_index = 0;
  int killed = -1;  // which copy of the current press the channel destroys
  for (uint32_t step = 0; step < 20 * 300 * kPresses; ++step) {
    uint32_t us = step * trig::kSampleUs;
    uint32_t ms = us / 1000;
    bool closed = (ms % 300) >= 10 && (ms % 300) < 60 && ms < 300u * kPresses;
    if (us % 1000 == 0) {
      handle.update(ms, closed);
      uint8_t out[trig::kFrameBytes];
      if (!sending && handle.next_copy(ms, out)) {
        enc.begin(out);
        sending = true;
        if (out[4] == 0) killed = static_cast<int>(rng() % 4);  // 3 = none
        copy_index = out[4];
      }
    }
    if (sending && us % trig::kHalfBitUs == 0 && !enc.next(&level)) {
      sending = false;
      handle.copy_done(ms);
    }
    uint8_t sample = level;
    if (sending && copy_index == killed) sample = static_cast<uint8_t>(rng() & 1);
    if (!sending && rng() % 50 == 0) sample = 1;  // sparse noise between frames
    if (dec.feed(sample)) {
      size_t n = rx.on_frame(dec.bytes(), ms, line, sizeof line);
      if (n) lines.emplace_back(line, n);
    }
  }
  CHECK_EQ(lines.size(), static_cast<size_t>(kPresses));
  for (size_t k = 0; k < lines.size(); ++k) {
    std::string prefix = "$TRG," + std::to_string(k + 1) + ",4,";
    CHECK(lines[k].rfind(prefix, 0) == 0);
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s test_vectors.json\n", argv[0]);
    return 2;
  }
  std::ifstream in(argv[1]);
  if (!in) {
    std::fprintf(stderr, "cannot read %s\n", argv[1]);
    return 2;
  }
  std::stringstream text;
  text << in.rdbuf();
  try {
    g_vectors = mini_json::parse(text.str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", argv[1], e.what());
    return 2;
  }
  int failed_tests = 0;
  for (const auto& t : registry()) {
    g_current = t.name;
    int before = g_failures;
    try {
      t.body();
    } catch (const std::exception& e) {
      ++g_failures;
      std::fprintf(stderr, "FAIL %s: exception: %s\n", t.name, e.what());
    }
    if (g_failures != before) ++failed_tests;
  }
  std::printf("firmware host tests: %zu tests, %d checks, %d failed tests\n", registry().size(),
              g_checks, failed_tests);
  return failed_tests ? 1 : 0;
}
