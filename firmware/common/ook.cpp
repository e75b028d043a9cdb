#include "ook.h"

namespace trig {

namespace {

// Manchester of the 16-bit sync word (bits 15..k): the pattern the decoder hunts for.
constexpr uint32_t sync_pattern(int k) {
  return k > 15 ? 0u : ((sync_pattern(k + 1) << 2) | (((kSyncWord >> k) & 1) ? 0x1u : 0x2u));
}
const uint32_t kSyncHalfBits = sync_pattern(0);  // 1 -> low,high ; 0 -> high,low

const uint16_t kDataHalfBits = 2 * 8 * kFrameBytes;

}  // namespace

uint8_t frame_half_bit(const uint8_t bytes[kFrameBytes], uint16_t i) {
  uint16_t bit_index = i >> 1;
  uint8_t bit;
  if (bit_index < kPreambleBits) {
    bit = (bit_index & 1) ? 0 : 1;  // 1010...
  } else if (bit_index < kPreambleBits + 16) {
    bit = (kSyncWord >> (15 - (bit_index - kPreambleBits))) & 1;
  } else {
    uint16_t k = bit_index - kPreambleBits - 16;
    bit = (bytes[k >> 3] >> (7 - (k & 7))) & 1;
  }
  return (i & 1) ? bit : static_cast<uint8_t>(!bit);
}

void ManchesterEncoder::begin(const uint8_t bytes[kFrameBytes]) {
  for (uint8_t k = 0; k < kFrameBytes; ++k) bytes_[k] = bytes[k];
  index_ = 0;
}

bool ManchesterEncoder::next(uint8_t* level) {
  if (index_ >= kFrameHalfBits) {
    *level = 0;
    return false;
  }
  *level = frame_half_bit(bytes_, index_++);
  return true;
}

void OokDecoder::reset() {
  raw_ = 0;
  level_ = 0;
  run_ = 0;
  prev_run_ = 0;
  prev_level_ = 0;
  avg16_ = 0;
  streak_ = 0;
  diff_ = 0;
  hunt();
}

void OokDecoder::measure_stretch(uint8_t run, uint8_t value) {
  // A preamble period: a high and a low run of two half-bits each, 3.4 to 4.6 half-bits
  // together (clock error, jitter), each 1 to 3 half-bits whatever the stretch.
  const uint16_t s = kSamplesPerHalfBit;
  uint16_t sum = static_cast<uint16_t>(run + prev_run_);
  bool period = prev_level_ != value && 5 * sum >= 17 * s && 5 * sum <= 23 * s && run >= s &&
                run <= 3 * s && prev_run_ >= s && prev_run_ <= 3 * s;
  // high minus low, x16; averaged over the periods (edge jitter makes each one noisy)
  int16_t d16 = static_cast<int16_t>(16 * (value ? run - prev_run_ : prev_run_ - run));
  if (period && streak_ >= 4 && (d16 - avg16_ > 80 || avg16_ - d16 > 80)) {
    period = false;  // not like the periods before it: the preamble's end, or noise
  }
  if (!period) {
    streak_ = 0;
    return;
  }
  // shifts, not divisions: this runs in the sampling interrupt (arithmetic shift on AVR)
  avg16_ = streak_ == 0 ? d16 : static_cast<int16_t>(avg16_ + ((d16 - avg16_) >> 2));
  if (streak_ < 255) ++streak_;
  // 8 periods in a row: only a preamble has that many (its 16 bits give 14, a sync word 4)
  if (streak_ < kStretchPeriods) return;
  const int16_t lim = 16 * 2 * kMaxStretchSamples;
  if (avg16_ >= -lim && avg16_ <= lim) {
    diff_ = static_cast<int8_t>((avg16_ + 8) >> 4);  // rounded to the nearest sample
  }
}

void OokDecoder::hunt() {
  shift_ = 0;
  in_data_ = false;
  data_half_bits_ = 0;
  first_half_ = 0;
}

bool OokDecoder::feed(uint8_t sample) {
  raw_ = static_cast<uint8_t>(((raw_ << 1) | (sample ? 1 : 0)) & 0x07);
  uint8_t ones = (raw_ & 1) + ((raw_ >> 1) & 1) + ((raw_ >> 2) & 1);
  uint8_t level = ones >= 2 ? 1 : 0;
  if (level == level_) {
    if (run_ < 255) ++run_;
    // The frame's last half-bit may run into the idle level: take it once it is long enough.
    if (in_data_ && data_half_bits_ == kDataHalfBits - 1 && run_ == kShortMin) {
      return half_bit(level_);
    }
    if (in_data_ && 2 * run_ + (level_ ? -diff_ : diff_) > 2 * kLongMax) hunt();
    return false;
  }
  uint8_t run = run_;
  uint8_t value = level_;
  level_ = level;
  run_ = 1;
  if (!in_data_) measure_stretch(run, value);
  prev_run_ = run;
  prev_level_ = value;
  // twice the run, corrected by the stretch: highs shortened, lows lengthened by it
  int16_t twice = static_cast<int16_t>(2 * run + (value ? -diff_ : diff_));
  uint8_t count;
  if (twice >= 2 * kShortMin && twice < 2 * kLongMin) {
    count = 1;
  } else if (twice >= 2 * kLongMin && twice <= 2 * kLongMax) {
    count = 2;
  } else {
    hunt();
    return false;
  }
  bool done = false;
  for (uint8_t k = 0; k < count && !done; ++k) done = half_bit(value);
  return done;
}

bool OokDecoder::half_bit(uint8_t value) {
  if (!in_data_) {
    shift_ = (shift_ << 1) | value;
    if (shift_ == kSyncHalfBits) {
      in_data_ = true;
      data_half_bits_ = 0;
    }
    return false;
  }
  if ((data_half_bits_ & 1) == 0) {
    first_half_ = value;
    ++data_half_bits_;
    return false;
  }
  if (first_half_ == value) {  // no mid-bit transition: not Manchester
    hunt();
    return false;
  }
  uint16_t bit_index = data_half_bits_ >> 1;
  uint8_t& byte = bytes_[bit_index >> 3];
  byte = static_cast<uint8_t>((byte << 1) | value);  // low,high = 1
  ++data_half_bits_;
  if (data_half_bits_ == kDataHalfBits) {
    hunt();
    return true;
  }
  return false;
}

}  // namespace trig
