#include "handle_logic.h"

namespace trig {

bool Debouncer::update(uint32_t now_ms, bool raw) {
  if (raw != last_raw_) {
    last_raw_ = raw;
    since_ms_ = now_ms;
    return false;
  }
  if (raw != stable_ && now_ms - since_ms_ >= stable_ms_) {
    stable_ = raw;
    return raw;
  }
  return false;
}

void HandleController::update(uint32_t now_ms, bool button_closed) {
  if (debounce_.update(now_ms, button_closed) && pending_ < kMaxPending) ++pending_;
}

bool HandleController::next_copy(uint32_t now_ms, uint8_t out[kFrameBytes]) {
  if (sending_) return false;
  if (!in_burst_) {
    if (pending_ == 0) return false;
    --pending_;
    ++seq_;
    copy_ = 0;
    in_burst_ = true;
    next_ms_ = now_ms;
  }
  if (static_cast<int32_t>(now_ms - next_ms_) < 0) return false;
  Frame frame = {kTypePress, id_, seq_, copy_};
  pack_frame(frame, out);
  sending_ = true;
  return true;
}

void HandleController::copy_done(uint32_t now_ms) {
  sending_ = false;
  if (++copy_ >= kCopies) {
    in_burst_ = false;
    led_until_ms_ = now_ms + kLedHoldMs;
  }
  next_ms_ = now_ms + kCopyGapMs;
}

bool HandleController::led_on(uint32_t now_ms) const {
  return in_burst_ || sending_ || static_cast<int32_t>(now_ms - led_until_ms_) < 0;
}

}  // namespace trig
