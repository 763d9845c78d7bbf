// frame.h - CRC-8 and the fixed-width hex telemetry frame (PROTOCOL.md "Telemetry").
#ifndef BBLAB_FRAME_H
#define BBLAB_FRAME_H

#include <stdint.h>

#include "protocol.h"

namespace bbrig {

// CRC-8/SMBUS: polynomial 0x07, init 0x00, no reflection, no final XOR. Four bits at a time
// from a 16-entry table (entry n = the CRC register after shifting n<<4 four times): about
// 20 cycles a byte on the AVR instead of about 70 bit by bit, for 16 bytes of RAM.
inline uint8_t crc8_update(uint8_t crc, uint8_t byte) {
  static const uint8_t kNibble[16] = {0x00, 0x07, 0x0E, 0x09, 0x1C, 0x1B, 0x12, 0x15,
                                      0x38, 0x3F, 0x36, 0x31, 0x24, 0x23, 0x2A, 0x2D};
  crc ^= byte;
  for (uint8_t half = 0; half < 2; ++half) {
    // (crc << 4) ^ T[crc >> 4], written as a nibble swap: avr-gcc makes that one `swap`
    // instruction, where `crc >> 4` becomes a 16-bit shift loop.
    uint8_t sw = (uint8_t)((uint8_t)(crc << 4) | (uint8_t)(crc >> 4));
    crc = (uint8_t)((sw & 0xF0u) ^ kNibble[sw & 0x0Fu]);
  }
  return crc;
}

// The same, bit by bit: the reference the table is checked against (tests/firmware/).
inline uint8_t crc8_update_bitwise(uint8_t crc, uint8_t byte) {
  crc ^= byte;
  for (uint8_t i = 0; i < 8; ++i) {
    crc = (crc & 0x80u) ? (uint8_t)((crc << 1) ^ 0x07u) : (uint8_t)(crc << 1);
  }
  return crc;
}

inline uint8_t crc8(const uint8_t* data, uint16_t n) {
  uint8_t crc = 0;
  for (uint16_t i = 0; i < n; ++i) crc = crc8_update(crc, data[i]);
  return crc;
}

// One telemetry frame, in wire units (integers).
struct Frame {
  uint16_t seq;      // frame counter
  uint32_t t_us;     // board time at the start of the control step, µs
  uint16_t adc;      // raw tilt ADC, counts (10 bit)
  uint16_t echo_us;  // raw PING echo, µs; 0 = none
  int16_t xm;        // measured x, 0.1 mm
  int16_t thm;       // measured theta, 0.1 mrad
  int16_t x;         // estimate x, 0.1 mm
  int16_t xd;        // estimate dx/dt, 0.1 mm/s
  int16_t th;        // estimate theta, 0.1 mrad
  int16_t thd;       // estimate dtheta/dt, mrad/s
  int16_t u;         // commanded voltage, mV
  uint8_t flags;     // status bits
};

// One upper-case hex digit of n (0..15).
inline char hex_digit(uint8_t n) {
  static const char kHex[16] = {'0', '1', '2', '3', '4', '5', '6', '7',
                                '8', '9', 'A', 'B', 'C', 'D', 'E', 'F'};
  return kHex[n];
}

// High and low nibble of a byte (the swap form again, see crc8_update).
inline uint8_t hi_nibble(uint8_t b) {
  return (uint8_t)(((uint8_t)(b << 4) | (uint8_t)(b >> 4)) & 0x0Fu);
}

// Write the low `digits` hex digits of v, upper case, most significant first.
inline char* put_hex(char* p, uint32_t v, uint8_t digits) {
  for (uint8_t i = digits; i > 0; --i) {
    p[i - 1] = hex_digit((uint8_t)(v & 0xFu));
    v >>= 4;
  }
  return p + digits;
}

// Four hex digits of v at p.
inline char* put_hex16(char* p, uint16_t v) {
  uint8_t hi = (uint8_t)(v >> 8);
  uint8_t lo = (uint8_t)v;
  p[0] = hex_digit(hi_nibble(hi));
  p[1] = hex_digit(hi & 0x0Fu);
  p[2] = hex_digit(hi_nibble(lo));
  p[3] = hex_digit(lo & 0x0Fu);
  return p + 4;
}

// Encode `f` into out[0..53]; returns kFrameLen. No terminating NUL is written.
// 16-bit pieces only (no 32-bit shifts): about 2500 cycles on the AVR, CRC included.
inline uint8_t encode_frame(const Frame& f, char* out) {
  char* p = out;
  *p++ = 'T';
  p = put_hex16(p, f.seq);
  p = put_hex16(p, (uint16_t)(f.t_us >> 16));
  p = put_hex16(p, (uint16_t)f.t_us);
  uint8_t adc_lo = (uint8_t)f.adc;             // 3 hex digits (10-bit ADC)
  *p++ = hex_digit((uint8_t)(f.adc >> 8) & 0x0Fu);
  *p++ = hex_digit(hi_nibble(adc_lo));
  *p++ = hex_digit(adc_lo & 0x0Fu);
  const uint16_t words[] = {f.echo_us, (uint16_t)f.xm, (uint16_t)f.thm, (uint16_t)f.x,
                            (uint16_t)f.xd, (uint16_t)f.th, (uint16_t)f.thd, (uint16_t)f.u};
  for (uint8_t k = 0; k < sizeof(words) / sizeof(words[0]); ++k) p = put_hex16(p, words[k]);
  *p++ = hex_digit(hi_nibble(f.flags));
  *p++ = hex_digit(f.flags & 0x0Fu);
  uint8_t crc = crc8((const uint8_t*)out, (uint16_t)(p - out));
  *p++ = '*';
  *p++ = hex_digit(hi_nibble(crc));
  *p++ = hex_digit(crc & 0x0Fu);
  *p++ = '\n';
  return (uint8_t)(p - out);
}

}  // namespace bbrig

#endif  // BBLAB_FRAME_H
