// convert.h - sensor conversions and wire-unit rounding (PROTOCOL.md "Conversions").
#ifndef BBLAB_CONVERT_H
#define BBLAB_CONVERT_H

#include <math.h>
#include <stdint.h>

namespace bbrig {

// Tilt sensor SCA100T-D02: 10-bit ADC on a 5 V reference, 2 V/g around its level output.
const float kAdcMvPerCount = 5000.0f / 1023.0f;   // mV per ADC count
const float kTiltPerMv = 1.0f / 2000.0f;          // g per mV (2 V/g)
// PING: c = 1130 ft/s = 344.424 m/s; the echo is a round trip, so metres per µs of echo:
const float kPingMPerUs = 0.344424e-3f / 2.0f;    // 0.000172212 m/µs

// ADC counts -> millivolts.
inline float adc_to_mv(uint16_t adc) { return (float)adc * kAdcMvPerCount; }

// ADC counts -> beam angle (rad): asin(clamp((V - level)/2000 mV, -1, 1)).
inline float tilt_angle(uint16_t adc, float level_mv) {
  float s = (adc_to_mv(adc) - level_mv) * kTiltPerMv;
  if (s > 1.0f) s = 1.0f;
  if (s < -1.0f) s = -1.0f;
  return asinf(s);
}

// PING echo (µs, round trip) -> spool position x from the beam centre (m): d - CAL_PING.
inline float echo_to_x(uint16_t echo_us, float ping_to_centre_m) {
  return (float)echo_us * kPingMPerUs - ping_to_centre_m;
}

// Round to nearest, halves away from zero (lroundf), clamp to int16; NaN -> 0.
inline int16_t round_i16(float v) {
  if (!(fabsf(v) < 32767.5f)) {
    if (!(v == v)) return 0;
    return v > 0.0f ? (int16_t)32767 : (int16_t)-32768;
  }
  long r = lroundf(v);
  if (r < -32768L) r = -32768L;   // only v in (-32768.5, -32767.5]
  return (int16_t)r;
}

// SI value -> wire units (see the frame table in PROTOCOL.md).
inline int16_t wire_x(float x_m) { return round_i16(x_m * 1.0e4f); }          // 0.1 mm
inline int16_t wire_xd(float v_mps) { return round_i16(v_mps * 1.0e4f); }     // 0.1 mm/s
inline int16_t wire_th(float th_rad) { return round_i16(th_rad * 1.0e4f); }   // 0.1 mrad
inline int16_t wire_thd(float w_rps) { return round_i16(w_rps * 1.0e3f); }    // mrad/s
inline int16_t wire_u(float u_v) { return round_i16(u_v * 1.0e3f); }          // mV

}  // namespace bbrig

#endif  // BBLAB_CONVERT_H
