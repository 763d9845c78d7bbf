// frame.h - CRC-8 and the fixed-width hex telemetry frame (PROTOCOL.md "Telemetry").
#ifndef BBLAB_FRAME_H
#define BBLAB_FRAME_H

#include <stdint.h>

#include "protocol.h"

namespace bbrig {

// CRC-8/SMBUS: polynomial 0x07, init 0x00, no reflection, no final XOR.
inline uint8_t crc8_update(uint8_t crc, uint8_t byte) {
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

// Write the low `digits` hex digits of v, upper case, most significant first.
inline char* put_hex(char* p, uint32_t v, uint8_t digits) {
  static const char kHex[] = "0123456789ABCDEF";
  for (uint8_t i = digits; i > 0; --i) {
    p[i - 1] = kHex[v & 0xFu];
    v >>= 4;
  }
  return p + digits;
}

// Encode `f` into out[0..53]; returns kFrameLen. No terminating NUL is written.
inline uint8_t encode_frame(const Frame& f, char* out) {
  char* p = out;
  *p++ = 'T';
  p = put_hex(p, f.seq, 4);
  p = put_hex(p, f.t_us, 8);
  p = put_hex(p, f.adc, 3);
  p = put_hex(p, f.echo_us, 4);
  p = put_hex(p, (uint16_t)f.xm, 4);
  p = put_hex(p, (uint16_t)f.thm, 4);
  p = put_hex(p, (uint16_t)f.x, 4);
  p = put_hex(p, (uint16_t)f.xd, 4);
  p = put_hex(p, (uint16_t)f.th, 4);
  p = put_hex(p, (uint16_t)f.thd, 4);
  p = put_hex(p, (uint16_t)f.u, 4);
  p = put_hex(p, f.flags, 2);
  uint8_t crc = crc8((const uint8_t*)out, (uint16_t)(p - out));
  *p++ = '*';
  p = put_hex(p, crc, 2);
  *p++ = '\n';
  return (uint8_t)(p - out);
}

}  // namespace bbrig

#endif  // BBLAB_FRAME_H
