// frame.h - CRC-8 and the fixed-width hex telemetry frame (PROTOCOL.md "Telemetry").
#ifndef BBLAB_FRAME_H
#define BBLAB_FRAME_H

#include <stdint.h>
#if defined(__AVR__)
#include <avr/pgmspace.h>
#endif

#include "protocol.h"

namespace bbrig {

// The core's constant tables live in flash on the AVR (PROGMEM, read with lpm), in plain
// arrays elsewhere.
#if defined(__AVR__)
#define BBRIG_ROM PROGMEM
#define BBRIG_ROM_BYTE(p) pgm_read_byte(p)
#else
#define BBRIG_ROM
#define BBRIG_ROM_BYTE(p) (*(p))
#endif

// CRC-8/SMBUS: polynomial 0x07, init 0x00, no reflection, no final XOR. One lookup a byte in
// a 256-entry table (entry n = the CRC register after shifting n in with a zero byte), kept
// in flash: about 8 cycles a byte on the AVR (bit by bit: about 70).
static const uint8_t kCrc8Table[256] BBRIG_ROM = {
    0x00, 0x07, 0x0E, 0x09, 0x1C, 0x1B, 0x12, 0x15, 0x38, 0x3F, 0x36, 0x31,
    0x24, 0x23, 0x2A, 0x2D, 0x70, 0x77, 0x7E, 0x79, 0x6C, 0x6B, 0x62, 0x65,
    0x48, 0x4F, 0x46, 0x41, 0x54, 0x53, 0x5A, 0x5D, 0xE0, 0xE7, 0xEE, 0xE9,
    0xFC, 0xFB, 0xF2, 0xF5, 0xD8, 0xDF, 0xD6, 0xD1, 0xC4, 0xC3, 0xCA, 0xCD,
    0x90, 0x97, 0x9E, 0x99, 0x8C, 0x8B, 0x82, 0x85, 0xA8, 0xAF, 0xA6, 0xA1,
    0xB4, 0xB3, 0xBA, 0xBD, 0xC7, 0xC0, 0xC9, 0xCE, 0xDB, 0xDC, 0xD5, 0xD2,
    0xFF, 0xF8, 0xF1, 0xF6, 0xE3, 0xE4, 0xED, 0xEA, 0xB7, 0xB0, 0xB9, 0xBE,
    0xAB, 0xAC, 0xA5, 0xA2, 0x8F, 0x88, 0x81, 0x86, 0x93, 0x94, 0x9D, 0x9A,
    0x27, 0x20, 0x29, 0x2E, 0x3B, 0x3C, 0x35, 0x32, 0x1F, 0x18, 0x11, 0x16,
    0x03, 0x04, 0x0D, 0x0A, 0x57, 0x50, 0x59, 0x5E, 0x4B, 0x4C, 0x45, 0x42,
    0x6F, 0x68, 0x61, 0x66, 0x73, 0x74, 0x7D, 0x7A, 0x89, 0x8E, 0x87, 0x80,
    0x95, 0x92, 0x9B, 0x9C, 0xB1, 0xB6, 0xBF, 0xB8, 0xAD, 0xAA, 0xA3, 0xA4,
    0xF9, 0xFE, 0xF7, 0xF0, 0xE5, 0xE2, 0xEB, 0xEC, 0xC1, 0xC6, 0xCF, 0xC8,
    0xDD, 0xDA, 0xD3, 0xD4, 0x69, 0x6E, 0x67, 0x60, 0x75, 0x72, 0x7B, 0x7C,
    0x51, 0x56, 0x5F, 0x58, 0x4D, 0x4A, 0x43, 0x44, 0x19, 0x1E, 0x17, 0x10,
    0x05, 0x02, 0x0B, 0x0C, 0x21, 0x26, 0x2F, 0x28, 0x3D, 0x3A, 0x33, 0x34,
    0x4E, 0x49, 0x40, 0x47, 0x52, 0x55, 0x5C, 0x5B, 0x76, 0x71, 0x78, 0x7F,
    0x6A, 0x6D, 0x64, 0x63, 0x3E, 0x39, 0x30, 0x37, 0x22, 0x25, 0x2C, 0x2B,
    0x06, 0x01, 0x08, 0x0F, 0x1A, 0x1D, 0x14, 0x13, 0xAE, 0xA9, 0xA0, 0xA7,
    0xB2, 0xB5, 0xBC, 0xBB, 0x96, 0x91, 0x98, 0x9F, 0x8A, 0x8D, 0x84, 0x83,
    0xDE, 0xD9, 0xD0, 0xD7, 0xC2, 0xC5, 0xCC, 0xCB, 0xE6, 0xE1, 0xE8, 0xEF,
    0xFA, 0xFD, 0xF4, 0xF3};

#if defined(__GNUC__)
__attribute__((always_inline))
#endif
inline uint8_t crc8_update(uint8_t crc, uint8_t byte) {
  return BBRIG_ROM_BYTE(&kCrc8Table[(uint8_t)(crc ^ byte)]);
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

#if defined(__GNUC__)
#define BBRIG_INLINE __attribute__((always_inline)) inline
#else
#define BBRIG_INLINE inline
#endif

// One upper-case hex digit of n (0..15), by arithmetic (no table).
BBRIG_INLINE char hex_digit(uint8_t n) { return (char)(n < 10u ? '0' + n : 'A' - 10 + n); }

// High and low nibble of a byte; the high one by a nibble swap: avr-gcc makes that one
// `swap` instruction, where `b >> 4` becomes a shift loop.
BBRIG_INLINE uint8_t hi_nibble(uint8_t b) {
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

// Two hex digits of a byte at p, and their CRC into *crc (always inlined: a call costs as
// much as the work).
BBRIG_INLINE char* put_hex8_crc(char* p, uint8_t b, uint8_t* crc) {
  char h = hex_digit(hi_nibble(b));
  char l = hex_digit(b & 0x0Fu);
  p[0] = h;
  p[1] = l;
  *crc = crc8_update(crc8_update(*crc, (uint8_t)h), (uint8_t)l);
  return p + 2;
}

// Four hex digits of v at p.
inline char* put_hex16(char* p, uint16_t v) {
  uint8_t crc = 0;
  p = put_hex8_crc(p, (uint8_t)(v >> 8), &crc);
  return put_hex8_crc(p, (uint8_t)v, &crc);
}

// Encode `f` into out[0..53]; returns kFrameLen. No terminating NUL is written.
// The fields' bytes in wire order, then one loop writes their hex digits and the CRC.
inline uint8_t encode_frame(const Frame& f, char* out) {
  const uint16_t th = (uint16_t)(f.t_us >> 16), tl = (uint16_t)f.t_us;
  const uint8_t raw[24] = {
      (uint8_t)(f.seq >> 8), (uint8_t)f.seq, (uint8_t)(th >> 8), (uint8_t)th,
      (uint8_t)(tl >> 8), (uint8_t)tl, (uint8_t)f.adc,   // after the ADC's 3rd digit, below
      (uint8_t)((uint16_t)f.echo_us >> 8), (uint8_t)f.echo_us,
      (uint8_t)((uint16_t)f.xm >> 8), (uint8_t)f.xm, (uint8_t)((uint16_t)f.thm >> 8),
      (uint8_t)f.thm, (uint8_t)((uint16_t)f.x >> 8), (uint8_t)f.x,
      (uint8_t)((uint16_t)f.xd >> 8), (uint8_t)f.xd, (uint8_t)((uint16_t)f.th >> 8),
      (uint8_t)f.th, (uint8_t)((uint16_t)f.thd >> 8), (uint8_t)f.thd,
      (uint8_t)((uint16_t)f.u >> 8), (uint8_t)f.u, f.flags};
  char* p = out;
  *p++ = 'T';
  uint8_t crc = crc8_update(0, 'T');
  for (uint8_t k = 0; k < sizeof raw; ++k) {
    if (k == 6) {   // the 10-bit ADC has 3 digits: its high one first
      char a = hex_digit((uint8_t)(f.adc >> 8) & 0x0Fu);
      *p++ = a;
      crc = crc8_update(crc, (uint8_t)a);
    }
    p = put_hex8_crc(p, raw[k], &crc);
  }
  *p++ = '*';
  p[0] = hex_digit(hi_nibble(crc));
  p[1] = hex_digit(crc & 0x0Fu);
  p[2] = '\n';
  return (uint8_t)(p + 3 - out);
}

}  // namespace bbrig

#endif  // BBLAB_FRAME_H
