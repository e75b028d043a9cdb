// The receiver at the PC (Arduino Uno): samples a 433 MHz receiver module's data pin every
// 50 us, decodes the handle's frames, drops the repeated copies and writes one "$TRG" line per
// press on the USB serial port (115200 baud), after a "$HEL" line at boot. At each press it also
// puts a 1 ms pulse on D8, the trigger output for hardware-triggered cameras.
// Wiring: receiver DATA on D11, LED on D13 (blinks per press), camera trigger out on D8.
// All logic is in firmware/common (host-tested); this file only binds it to pins and timers.
#include <avr/interrupt.h>
#include <avr/io.h>

#include "ook.h"
#include "protocol.h"
#include "receiver_logic.h"

const uint8_t kRxPin = 11;
const uint8_t kLedPin = 13;
const uint8_t kTriggerOutPin = 8;      // rising edge at each reported press
const uint16_t kTriggerPulseUs = 1000;
const uint16_t kBlinkMs = 50;
const char kName[] = "probescan-rx";

trig::OokDecoder g_decoder;
trig::ReceiverController g_receiver;
volatile uint8_t* g_rx_port;
uint8_t g_rx_mask;
// One-frame mailbox from the sampling interrupt to loop().
volatile bool g_frame_ready = false;
volatile uint8_t g_frame[trig::kFrameBytes];
uint32_t g_led_until = 0;
bool g_pulse_on = false;
uint32_t g_pulse_from_us = 0;

ISR(TIMER2_COMPA_vect) {
  uint8_t sample = (*g_rx_port & g_rx_mask) ? 1 : 0;
  if (g_decoder.feed(sample) && !g_frame_ready) {
    const uint8_t* bytes = g_decoder.bytes();
    for (uint8_t k = 0; k < trig::kFrameBytes; ++k) g_frame[k] = bytes[k];
    g_frame_ready = true;
  }
}

void setup() {
  pinMode(kRxPin, INPUT);
  pinMode(kLedPin, OUTPUT);
  pinMode(kTriggerOutPin, OUTPUT);
  digitalWrite(kTriggerOutPin, LOW);
  g_rx_port = portInputRegister(digitalPinToPort(kRxPin));
  g_rx_mask = digitalPinToBitMask(kRxPin);
  Serial.begin(115200);
  char line[trig::kMaxLine + 1];
  size_t n = trig::format_hello_line(line, sizeof line, kName, trig::kFirmwareVersion,
                                     trig::kProtocolVersion);
  Serial.write(reinterpret_cast<const uint8_t*>(line), n);
  // Timer 2 in CTC mode, prescaler 8: 16 MHz / 8 / 100 = 20 kHz, one sample per interrupt.
  TCCR2A = _BV(WGM21);
  TCCR2B = _BV(CS21);
  OCR2A = 99;
  TCNT2 = 0;
  TIMSK2 = _BV(OCIE2A);
}

void loop() {
  uint32_t now = millis();
  if (g_frame_ready) {
    uint8_t bytes[trig::kFrameBytes];
    noInterrupts();
    for (uint8_t k = 0; k < trig::kFrameBytes; ++k) bytes[k] = g_frame[k];
    g_frame_ready = false;
    interrupts();
    char line[trig::kMaxLine + 1];
    size_t n = g_receiver.on_frame(bytes, now, line, sizeof line);
    if (n) {
      digitalWrite(kTriggerOutPin, HIGH);  // the cameras first, then the line
      g_pulse_on = true;
      g_pulse_from_us = micros();
      Serial.write(reinterpret_cast<const uint8_t*>(line), n);
      g_led_until = now + kBlinkMs;
    }
  }
  if (g_pulse_on && micros() - g_pulse_from_us >= kTriggerPulseUs) {
    digitalWrite(kTriggerOutPin, LOW);
    g_pulse_on = false;
  }
  digitalWrite(kLedPin, static_cast<int32_t>(now - g_led_until) < 0 ? HIGH : LOW);
}
