// On-off keying with Manchester line coding: the transmitter's half-bit sequencer and the
// receiver's sampling decoder. Both are driven by a timer interrupt in the sketches and by
// plain loops in the tests; neither allocates or calls the Arduino core.
#ifndef PROBESCAN_TRIGGER_OOK_H
#define PROBESCAN_TRIGGER_OOK_H

#include <stdint.h>

#include "protocol.h"

namespace trig {

// Half-bits of one frame on the air: preamble, sync word, kFrameBytes bytes, MSB first.
// Manchester as IEEE 802.3: a 1 is low then high, a 0 high then low (1 = carrier on).
const uint16_t kFrameHalfBits = 2 * (kPreambleBits + 16 + 8 * kFrameBytes);

// The level of half-bit i (0 .. kFrameHalfBits-1) of the frame carrying `bytes`.
uint8_t frame_half_bit(const uint8_t bytes[kFrameBytes], uint16_t i);

// Feeds a frame's half-bits one per call (every kHalfBitUs from a timer interrupt).
class ManchesterEncoder {
 public:
  ManchesterEncoder() : index_(kFrameHalfBits) {}
  void begin(const uint8_t bytes[kFrameBytes]);
  // The next level to put on the transmitter pin; false (and level 0) once the frame is done.
  bool next(uint8_t* level);
  bool busy() const { return index_ < kFrameHalfBits; }

 private:
  uint8_t bytes_[kFrameBytes];
  uint16_t index_;
};

// Receiver timing: the RF data pin is sampled every kSampleUs, 10 samples per half-bit.
const uint16_t kSampleUs = 50;
const uint8_t kSamplesPerHalfBit = kHalfBitUs / kSampleUs;
// A run of equal samples (after the 3-sample majority filter, and corrected for the
// module's pulse stretching) is one half-bit if it lasts 6 to 14.5 samples (300-725 us) and
// two if 15-26 (750-1300 us); anything else breaks the frame.
const uint8_t kShortMin = 6, kLongMin = 15, kLongMax = 26;
// Stretching: cheap (superregenerative) receiver modules lengthen every carrier pulse and
// shorten every gap by the same time, up to about 150 us at a few metres. In the preamble
// every run is two half-bits, so a high run minus the low run beside it is twice that
// stretch; the decoder averages it there (from the kStretchPeriods-th period in a row on,
// within kMaxStretchSamples) and corrects each run by it until the next preamble.
const uint8_t kMaxStretchSamples = 5;  // 250 us
const uint8_t kStretchPeriods = 8;

// Decodes frames from samples of the receiver module's data pin, one sample per call.
// Noise between frames (the module's AGC turns it up with no carrier) is rejected by the
// run-length limits, the 32-half-bit sync pattern and the caller's CRC check.
class OokDecoder {
 public:
  OokDecoder() { reset(); }
  void reset();
  // One sample (0 or 1); true when a whole frame has just been received: see bytes().
  bool feed(uint8_t sample);
  const uint8_t* bytes() const { return bytes_; }

 private:
  bool half_bit(uint8_t value);  // true when it completes a frame
  void hunt();
  void measure_stretch(uint8_t run, uint8_t value);

  uint8_t raw_;      // last three raw samples, for the majority filter
  uint8_t prev_run_;    // the run before the one that just ended, and its level
  uint8_t prev_level_;
  int16_t avg16_;       // high minus low run over the recent preamble periods, 1/16 sample
  uint8_t streak_;      // preamble-like periods in a row
  int8_t diff_;         // the measured high-minus-low difference (2 x stretch), samples
  uint8_t level_;    // filtered level of the current run
  uint8_t run_;      // samples in the current run
  uint32_t shift_;   // last 32 half-bits while hunting for the sync pattern
  bool in_data_;     // sync seen, collecting bytes
  uint16_t data_half_bits_;
  uint8_t first_half_;
  uint8_t bytes_[kFrameBytes];
};

}  // namespace trig

#endif
