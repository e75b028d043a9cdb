#include "protocol.h"

namespace trig {

uint8_t crc8(const uint8_t* data, size_t n) {
  uint8_t crc = 0;
  for (size_t i = 0; i < n; ++i) {
    crc ^= data[i];
    for (uint8_t b = 0; b < 8; ++b) {
      crc = (crc & 0x80) ? static_cast<uint8_t>((crc << 1) ^ 0x07) : static_cast<uint8_t>(crc << 1);
    }
  }
  return crc;
}

void pack_frame(const Frame& frame, uint8_t out[kFrameBytes]) {
  out[0] = static_cast<uint8_t>((kProtocolVersion << 4) | (frame.type & 0x0F));
  out[1] = frame.handle;
  out[2] = static_cast<uint8_t>(frame.seq >> 8);
  out[3] = static_cast<uint8_t>(frame.seq & 0xFF);
  out[4] = frame.copy;
  out[5] = crc8(out, kFrameBytes - 1);
}

FrameStatus unpack_frame(const uint8_t in[kFrameBytes], Frame* frame) {
  if (crc8(in, kFrameBytes - 1) != in[kFrameBytes - 1]) return kFrameBadCrc;
  if ((in[0] >> 4) != kProtocolVersion) return kFrameBadVersion;
  if ((in[0] & 0x0F) != kTypePress) return kFrameBadType;
  frame->type = in[0] & 0x0F;
  frame->handle = in[1];
  frame->seq = static_cast<uint16_t>((in[2] << 8) | in[3]);
  frame->copy = in[4];
  return kFrameOk;
}

namespace {

// Appends text to a line being built; records overflow instead of writing past cap.
struct LineWriter {
  char* buf;
  size_t cap;
  size_t n;
  bool overflow;
  void put(char c) {
    if (n + 1 < cap) {
      buf[n++] = c;
    } else {
      overflow = true;
    }
  }
  void text(const char* s) {
    while (*s) put(*s++);
  }
  void number(uint32_t v) {
    char digits[10];
    uint8_t k = 0;
    do {
      digits[k++] = static_cast<char>('0' + v % 10);
      v /= 10;
    } while (v);
    while (k) put(digits[--k]);
  }
  // Closes the sentence: "*HH\r\n" over everything after the leading '$'.
  size_t finish() {
    uint8_t x = 0;
    for (size_t i = 1; i < n; ++i) x ^= static_cast<uint8_t>(buf[i]);
    const char hex[] = "0123456789ABCDEF";
    put('*');
    put(hex[x >> 4]);
    put(hex[x & 0x0F]);
    put('\r');
    put('\n');
    if (overflow || cap == 0) {
      if (cap) buf[0] = '\0';
      return 0;
    }
    buf[n] = '\0';
    return n;
  }
};

}  // namespace

size_t format_trigger_line(char* buf, size_t cap, uint16_t seq, uint8_t handle, uint8_t copy,
                           uint32_t rx_ms) {
  LineWriter w = {buf, cap, 0, false};
  w.text("$TRG,");
  w.number(seq);
  w.put(',');
  w.number(handle);
  w.put(',');
  w.number(copy);
  w.put(',');
  w.number(rx_ms);
  return w.finish();
}

size_t format_hello_line(char* buf, size_t cap, const char* name, const char* version,
                         uint8_t protocol) {
  LineWriter w = {buf, cap, 0, false};
  w.text("$HEL,");
  w.text(name);
  w.put(',');
  w.text(version);
  w.put(',');
  w.number(protocol);
  return w.finish();
}

}  // namespace trig
