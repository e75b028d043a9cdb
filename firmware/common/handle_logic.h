// The handle (Arduino Nano in the probe): button debouncing and the transmit schedule.
#ifndef PROBESCAN_TRIGGER_HANDLE_LOGIC_H
#define PROBESCAN_TRIGGER_HANDLE_LOGIC_H

#include <stdint.h>

#include "protocol.h"

namespace trig {

// A button is pressed (or released) once its raw level has held for `stable_ms`; contact
// bounce shorter than that is ignored.
class Debouncer {
 public:
  explicit Debouncer(uint16_t stable_ms) : stable_ms_(stable_ms) {}
  // Raw reading (true = closed) at now_ms; true on the debounced press (closing) only.
  bool update(uint32_t now_ms, bool raw);
  bool pressed() const { return stable_; }
  // Released, and no bounce under way: nothing for update() to time.
  bool settled_open() const { return !stable_ && !last_raw_; }

 private:
  uint16_t stable_ms_;
  bool stable_ = false;
  bool last_raw_ = false;
  uint32_t since_ms_ = 0;
};

const uint16_t kDebounceMs = 20;
const uint16_t kLedHoldMs = 80;   // feedback blink after the last copy
const uint8_t kMaxPending = 4;    // presses queued while a burst is on the air

// Turns debounced presses into bursts of kCopies frames, kCopyGapMs apart.
// The sketch calls update() from loop(), starts the radio when next_copy() says so and
// calls copy_done() when the encoder has sent the last half-bit.
class HandleController {
 public:
  explicit HandleController(uint8_t handle_id, uint16_t debounce_ms = kDebounceMs)
      : id_(handle_id), debounce_(debounce_ms) {}
  void update(uint32_t now_ms, bool button_closed);
  // True when a copy should go on the air now; `out` then holds its bytes.
  bool next_copy(uint32_t now_ms, uint8_t out[kFrameBytes]);
  void copy_done(uint32_t now_ms);
  bool led_on(uint32_t now_ms) const;
  // Nothing to send, time or show: the sketch may power down until the button changes.
  bool idle(uint32_t now_ms) const {
    return !sending_ && !in_burst_ && pending_ == 0 && !led_on(now_ms) &&
           debounce_.settled_open();
  }
  uint16_t seq() const { return seq_; }
  uint8_t pending() const { return pending_; }

 private:
  uint8_t id_;
  Debouncer debounce_;
  uint16_t seq_ = 0;
  uint8_t pending_ = 0;
  bool sending_ = false;   // a copy is on the air
  bool in_burst_ = false;  // copies of seq_ remain
  uint8_t copy_ = 0;
  uint32_t next_ms_ = 0;   // earliest start of the next copy
  uint32_t led_until_ms_ = 0;
};

}  // namespace trig

#endif
