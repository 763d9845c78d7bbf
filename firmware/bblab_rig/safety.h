// safety.h - the four stops (PROTOCOL.md "Safety"), checked every period while armed.
#ifndef BBLAB_SAFETY_H
#define BBLAB_SAFETY_H

#include <math.h>
#include <stdint.h>

#include "convert.h"
#include "protocol.h"

namespace bbrig {

struct SafetyInputs {
  uint32_t since_rx_us;   // µs since the last valid host message
  uint16_t wdg_ms;        // LIM WDG
  uint16_t echo_us;       // this period's PING echo, µs (0 = none)
  uint16_t echo_max_us;   // LIM ECHO
  float th_meas;          // measured beam angle, rad
  float th_lim;           // LIM TH, rad
  float u;                // requested voltage, V
  float v_lim;            // LIM V, V
};

// Returns the flag of the first stop that trips, in protocol order, or 0 if none does.
// Comparisons are written so that a NaN trips (it is never "within" a limit).
inline uint8_t check_safety(const SafetyInputs& in) {
  if (in.since_rx_us > (uint32_t)in.wdg_ms * 1000u) return kFlagWdg;
  if (in.echo_us < kEchoMinUs || in.echo_us > in.echo_max_us) return kFlagBall;
  if (!abs_le(in.th_meas, in.th_lim)) return kFlagAngle;
  if (!abs_le(in.u, in.v_lim)) return kFlagVlim;
  return 0;
}

}  // namespace bbrig

#endif  // BBLAB_SAFETY_H
