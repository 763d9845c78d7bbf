// controller.h - state estimate from filtered differences, the state-feedback law and the
// PWM mapping (PROTOCOL.md "Conversions").
#ifndef BBLAB_CONTROLLER_H
#define BBLAB_CONTROLLER_H

#include <math.h>
#include <stdint.h>

#include "protocol.h"

namespace bbrig {

// State estimate x^ = (x, dx/dt, theta, dtheta/dt) in m, m/s, rad, rad/s. Positions are the
// measurements; velocities are filtered differences
//     v_k = a*v_{k-1} + (1 - a)*(p_k - p_{k-1})/T,   T = 10 ms,
// and v = 0 on the first update after restart().
class Estimator {
 public:
  Estimator() { restart(); }

  // The next update starts afresh (velocities 0, no previous position).
  void restart() {
    fresh_ = true;
    x = xd = th = thd = 0.0f;
  }

  // One control period with measured position x_m (m), angle th_m (rad), filter alpha.
  void update(float x_m, float th_m, float alpha) {
    if (fresh_) {
      xd = 0.0f;
      thd = 0.0f;
      fresh_ = false;
    } else {
      float b = (1.0f - alpha) * kPeriodHz;
      xd = alpha * xd + b * (x_m - x);
      thd = alpha * thd + b * (th_m - th);
    }
    x = x_m;
    th = th_m;
  }

  float x, xd, th, thd;

 private:
  bool fresh_;
};

// Gains of u = Nbar*r - K*x^ (V/m, V s/m, V/rad, V s/rad; Nbar in V/m).
struct Gains {
  float k[4];
  float nbar;
};

// Closed-loop control voltage (V).
inline float control_law(const Gains& g, float ref_m, const Estimator& e) {
  return g.nbar * ref_m - (g.k[0] * e.x + g.k[1] * e.xd + g.k[2] * e.th + g.k[3] * e.thd);
}

// PWM counts per volt: 255 counts at 12 V (exactly 21.25, so one float multiply).
const float kPwmPerVolt = 255.0f / 12.0f;

// duty = min(255, round(|u| * 255/12)), halves up; NaN -> 0.
inline uint8_t pwm_duty(float u) {
  float a = fabsf(u) * kPwmPerVolt;
  if (!(a < 254.5f)) return (a == a) ? 255u : 0u;
  uint16_t t = (uint16_t)a;          // truncation, a >= 0
  if (a - (float)t >= 0.5f) ++t;
  return (uint8_t)t;
}

// Direction pin level: high for u < 0.
inline bool pwm_reverse(float u) { return u < 0.0f; }

}  // namespace bbrig

#endif  // BBLAB_CONTROLLER_H
