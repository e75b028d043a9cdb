// The trigger's wire protocol: constants, CRC-8, the radio frame, the serial lines.
// Plain C++ (no Arduino calls, no heap, no STL): the same code runs on the ATmega328P and in
// the host unit tests. Described in docs/protocol.md; test vectors in
// firmware/protocol/test_vectors.json.
#ifndef PROBESCAN_TRIGGER_PROTOCOL_H
#define PROBESCAN_TRIGGER_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

namespace trig {

const uint8_t kProtocolVersion = 1;
const char kFirmwareVersion[] = "1.0.0";

// Radio: Manchester-coded OOK at 1000 bit/s, so one half-bit lasts 500 us: cheap receiver
// modules stretch pulses by up to about 150 us, which a half-bit of 250 us would not survive.
const uint16_t kHalfBitUs = 500;
// 1010...: a 500 Hz carrier square wave, 16 ms, that settles the receiver module's gain and
// data slicer and from which the decoder measures the module's pulse stretching.
const uint8_t kPreambleBits = 16;
const uint16_t kSyncWord = 0x2DD4;  // 16 bits, MSB first, right after the preamble
const uint8_t kFrameBytes = 6;      // version/type, handle, seq hi, seq lo, copy, CRC-8
const uint8_t kCopies = 3;          // each press is sent this many times
const uint8_t kCopyGapMs = 8;       // carrier off between two copies
const uint8_t kTypePress = 1;

// Receiver: duplicates of one press arrive within kCopies * 88 ms; a seq seen again from the
// same handle within this window is a repeat, later it is a new press (a rebooted handle).
const uint16_t kDuplicateWindowMs = 500;

// CRC-8, polynomial x^8 + x^2 + x + 1 (0x07), initial value 0, no reflection, no final XOR
// (CRC-8/SMBUS; check value of "123456789" is 0xF4).
uint8_t crc8(const uint8_t* data, size_t n);

struct Frame {
  uint8_t type;    // kTypePress
  uint8_t handle;  // which handle (0-255)
  uint16_t seq;    // press counter, 1 for the first press after power-up, wraps
  uint8_t copy;    // 0 .. kCopies-1
};

enum FrameStatus { kFrameOk = 0, kFrameBadCrc, kFrameBadVersion, kFrameBadType };

// Frame -> kFrameBytes bytes (CRC last).
void pack_frame(const Frame& frame, uint8_t out[kFrameBytes]);
// kFrameBytes bytes -> frame, checking CRC, version and type in that order.
FrameStatus unpack_frame(const uint8_t in[kFrameBytes], Frame* frame);

// Serial lines, NMEA-like: "$TRG,<seq>,<handle>,<copy>,<rx_ms>*HH\r\n" and
// "$HEL,<name>,<version>,<protocol>*HH\r\n", HH = XOR of the bytes between '$' and '*'.
// Each writes a NUL-terminated line into buf and returns its length, or 0 if cap is too small.
const size_t kMaxLine = 82;
size_t format_trigger_line(char* buf, size_t cap, uint16_t seq, uint8_t handle, uint8_t copy,
                           uint32_t rx_ms);
size_t format_hello_line(char* buf, size_t cap, const char* name, const char* version,
                         uint8_t protocol);

}  // namespace trig

#endif
