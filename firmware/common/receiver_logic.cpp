#include "receiver_logic.h"

namespace trig {

bool DuplicateFilter::accept(uint8_t handle, uint16_t seq, uint32_t now_ms) {
  Entry* slot = nullptr;
  for (uint8_t k = 0; k < kHandles; ++k) {
    if (entries_[k].used && entries_[k].handle == handle) slot = &entries_[k];
  }
  if (slot && slot->seq == seq && now_ms - slot->ms <= window_ms_) return false;
  if (!slot) {
    slot = &entries_[next_];
    next_ = static_cast<uint8_t>((next_ + 1) % kHandles);
  }
  *slot = Entry{true, handle, seq, now_ms};
  return true;
}

size_t ReceiverController::on_frame(const uint8_t bytes[kFrameBytes], uint32_t now_ms,
                                    char* line, size_t cap) {
  Frame frame;
  if (unpack_frame(bytes, &frame) != kFrameOk) {
    ++counts_.bad_frames;
    return 0;
  }
  if (!filter_.accept(frame.handle, frame.seq, now_ms)) {
    ++counts_.duplicates;
    return 0;
  }
  ++counts_.presses;
  return format_trigger_line(line, cap, frame.seq, frame.handle, frame.copy, now_ms);
}

}  // namespace trig
