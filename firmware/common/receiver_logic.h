// The receiver (Arduino Uno at the PC): frames to one serial line per press.
#ifndef PROBESCAN_TRIGGER_RECEIVER_LOGIC_H
#define PROBESCAN_TRIGGER_RECEIVER_LOGIC_H

#include <stddef.h>
#include <stdint.h>

#include "protocol.h"

namespace trig {

// Remembers the last seq of up to kHandles handles: a frame repeating it within the window is
// a copy of a press already reported.
class DuplicateFilter {
 public:
  explicit DuplicateFilter(uint16_t window_ms = kDuplicateWindowMs) : window_ms_(window_ms) {}
  // True when (handle, seq) at now_ms is a new press (and remembers it).
  bool accept(uint8_t handle, uint16_t seq, uint32_t now_ms);

 private:
  static const uint8_t kHandles = 4;
  struct Entry {
    bool used;
    uint8_t handle;
    uint16_t seq;
    uint32_t ms;
  };
  uint16_t window_ms_;
  Entry entries_[kHandles] = {};
  uint8_t next_ = 0;  // round-robin slot for a handle not seen yet
};

struct ReceiverCounts {
  uint16_t presses;
  uint16_t duplicates;
  uint16_t bad_frames;
};

class ReceiverController {
 public:
  // A decoded frame's bytes at now_ms; writes the "$TRG" line for a new press into `line`
  // and returns its length, or 0 for a bad frame or a duplicate copy.
  size_t on_frame(const uint8_t bytes[kFrameBytes], uint32_t now_ms, char* line, size_t cap);
  const ReceiverCounts& counts() const { return counts_; }

 private:
  DuplicateFilter filter_;
  ReceiverCounts counts_ = {0, 0, 0};
};

}  // namespace trig

#endif
