// convert.h - sensor conversions and wire-unit rounding (PROTOCOL.md "Conversions").
#ifndef BBLAB_CONVERT_H
#define BBLAB_CONVERT_H

#include <math.h>
#include <stdint.h>
#include <string.h>

namespace bbrig {

// Tilt sensor SCA100T-D02: 10-bit ADC on a 5 V reference, 2 V/g around its level output.
const float kAdcMvPerCount = 5000.0f / 1023.0f;   // mV per ADC count
const float kTiltPerMv = 1.0f / 2000.0f;          // g per mV (2 V/g)
// PING: c = 1130 ft/s = 344.424 m/s; the echo is a round trip, so metres per µs of echo:
const float kPingMPerUs = 0.344424e-3f / 2.0f;    // 0.000172212 m/µs

// ADC counts -> millivolts.
inline float adc_to_mv(uint16_t adc) { return (float)adc * kAdcMvPerCount; }

// A float's bits (IEEE 754 binary32).
inline uint32_t float_bits(float v) {
  uint32_t b;
  memcpy(&b, &v, sizeof b);
  return b;
}

// |a| <= b, for a limit b >= 0; false when a is NaN. Compared as the floats' bits, which
// order like the values for non-negative floats: a few cycles on the AVR, where a float
// compare takes about 60.
inline bool abs_le(float a, float b) { return (float_bits(a) & 0x7FFFFFFFu) <= float_bits(b); }

// Whether a float's sign bit is set.
inline bool sign_bit(float a) { return (float_bits(a) & 0x80000000u) != 0; }

// ADC counts -> beam angle (rad): asin(clamp((V - level)/2000 mV, -1, 1)).
inline float tilt_angle(uint16_t adc, float level_mv) {
  float s = (adc_to_mv(adc) - level_mv) * kTiltPerMv;
  if (!abs_le(s, 1.0f)) s = sign_bit(s) ? -1.0f : 1.0f;
  return asinf(s);
}

// PING echo (µs, round trip) -> spool position x from the beam centre (m): d - CAL_PING.
inline float echo_to_x(uint16_t echo_us, float ping_to_centre_m) {
  return (float)echo_us * kPingMPerUs - ping_to_centre_m;
}

// Round to nearest, halves away from zero (as lroundf), clamp to int16; NaN -> 0. Done on
// the float's bits: about 60 cycles on the AVR, where lroundf and the compares take 170.
// tests/firmware/test_core.cpp checks it against lroundf for every float up to 2^16.
inline int16_t round_i16(float v) {
  uint32_t b = float_bits(v);
  // Shifts by whole bytes only: avr-gcc turns any other 32-bit shift into a bit loop.
  uint8_t b3 = (uint8_t)(b >> 24), b2 = (uint8_t)(b >> 16);
  bool neg = (b3 & 0x80u) != 0;
  uint8_t e = (uint8_t)((uint8_t)(b3 << 1) | (uint8_t)(b2 >> 7));   // biased exponent
  if (e < 126) return 0;                                    // |v| < 0.5
  if (e >= 142) {                                           // |v| >= 32768, inf, NaN
    if (e == 255 && (b & 0x7FFFFFu)) return 0;
    return neg ? (int16_t)-32768 : (int16_t)32767;
  }
  // |v| = m * 2^(e - 150), m the 24-bit significand; q = m >> (s - 1) with s = 150 - e in
  // 9..24, from m >> 8 (bits 8..23 of b, bit 23 forced to the hidden 1).
  uint16_t q = (uint16_t)((uint16_t)(b >> 8) | 0x8000u);
  uint8_t sh = (uint8_t)(141 - e);                          // s - 9, 0..15
  if (sh >= 8) {
    q = (uint16_t)(q >> 8);
    sh = (uint8_t)(sh - 8);
  }
  q = (uint16_t)(q >> sh);
  uint16_t r = (uint16_t)((q >> 1) + (q & 1u));             // (q + 1) / 2: halves away from 0
  if (neg) return r >= 32768u ? (int16_t)-32768 : (int16_t)-(int16_t)r;
  return r > 32767u ? (int16_t)32767 : (int16_t)r;
}

// SI value -> wire units (see the frame table in PROTOCOL.md).
inline int16_t wire_x(float x_m) { return round_i16(x_m * 1.0e4f); }          // 0.1 mm
inline int16_t wire_xd(float v_mps) { return round_i16(v_mps * 1.0e4f); }     // 0.1 mm/s
inline int16_t wire_th(float th_rad) { return round_i16(th_rad * 1.0e4f); }   // 0.1 mrad
inline int16_t wire_thd(float w_rps) { return round_i16(w_rps * 1.0e3f); }    // mrad/s
inline int16_t wire_u(float u_v) { return round_i16(u_v * 1.0e3f); }          // mV

}  // namespace bbrig

#endif  // BBLAB_CONVERT_H
