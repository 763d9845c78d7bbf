// controller.h - the state estimate (filtered differences, or the v1.2 observer), the
// state-feedback law with optional integral action, and the PWM mapping (PROTOCOL.md
// "Conversions", "Controller modes").
#ifndef BBLAB_CONTROLLER_H
#define BBLAB_CONTROLLER_H

#include <math.h>
#include <stdint.h>

#include "convert.h"
#include "protocol.h"

namespace bbrig {

// The discrete observer's matrices (OBS PHI/GAM/L): x^ = x- + L (y - C x-), then
// x-' = Phi x^ + Gam u, with y = (x, theta) measured and C picking x^[0], x^[2]. Which
// entries are 0 or 1 is kept as bits, so a step skips those products without comparing
// floats (the result is the same: the skipped products are exact).
struct ObserverGains {
  float phi[4][4];
  float gam[4];
  float l[4][2];
  uint16_t phi_zero, phi_one;   // bit 4*i+j: phi[i][j] == 0, == 1
  uint8_t gam_zero;             // bit i: gam[i] == 0
  uint8_t l_zero;               // bit 2*i+j: l[i][j] == 0

  void clear() {
    for (uint8_t i = 0; i < 4; ++i) {
      for (uint8_t j = 0; j < 4; ++j) phi[i][j] = 0.0f;
      gam[i] = 0.0f;
      l[i][0] = l[i][1] = 0.0f;
    }
    phi_zero = 0xFFFFu;
    phi_one = 0;
    gam_zero = 0x0Fu;
    l_zero = 0xFFu;
  }

  static void mark(uint16_t* bits, uint8_t k, bool on) {
    if (on) {
      *bits = (uint16_t)(*bits | (1u << k));
    } else {
      *bits = (uint16_t)(*bits & ~(1u << k));
    }
  }

  // Entry k of PHI (row*4+col), GAM (row) or L (row*2+col) set to v.
  void set_phi(uint8_t k, float v) {
    phi[k >> 2][k & 3u] = v;
    mark(&phi_zero, k, v == 0.0f);
    mark(&phi_one, k, v == 1.0f);
  }
  void set_gam(uint8_t k, float v) {
    gam[k] = v;
    uint16_t b = gam_zero;
    mark(&b, k, v == 0.0f);
    gam_zero = (uint8_t)b;
  }
  void set_l(uint8_t k, float v) {
    l[k >> 1][k & 1u] = v;
    uint16_t b = l_zero;
    mark(&b, k, v == 0.0f);
    l_zero = (uint8_t)b;
  }
  bool loaded() const { return l_zero != 0xFFu; }   // some L entry nonzero
};

// State estimate x^ = (x, dx/dt, theta, dtheta/dt) in m, m/s, rad, rad/s.
//
// Filtered differences (EST FD, the v1.0 loop): positions are the measurements, velocities
//     v_k = a*v_{k-1} + (1 - a)*(p_k - p_{k-1})/T,   T = 10 ms,
// and v = 0 on the first update after restart().
//
// Observer (EST OBS), current form: the prediction x-_k = Phi x^_{k-1} + Gam u_{k-1} (u the
// voltage applied in the previous period), then x^_k = x-_k + L (y_k - C x-_k); on the first
// update after restart() x^ = (x_m, 0, th_m, 0).
class Estimator {
 public:
  Estimator() { restart(); }

  // The next update starts afresh.
  void restart() {
    fresh_ = true;
    predicted_ = false;
    x = xd = th = thd = 0.0f;
    xb_[0] = xb_[1] = xb_[2] = xb_[3] = 0.0f;
    u_prev_ = 0.0f;
  }

  // One control period with measured position x_m (m), angle th_m (rad), filter alpha and
  // b = (1 - alpha)/T (the caller keeps it: it changes only with alpha).
  void update(float x_m, float th_m, float alpha, float b) {
    if (fresh_) {
      xd = 0.0f;
      thd = 0.0f;
      fresh_ = false;
    } else {
      xd = alpha * xd + b * (x_m - x);
      thd = alpha * thd + b * (th_m - th);
    }
    x = x_m;
    th = th_m;
  }

  // The observer's prediction for this period. May be called before observe() (the sketch
  // does it while the ADC converts); observe() calls it if it was not.
  void predict(const ObserverGains& g) {
    if (fresh_ || predicted_) return;
    const float xh[4] = {x, xd, th, thd};
    const uint16_t zero = g.phi_zero, one = g.phi_one;
    const uint8_t gzero = g.gam_zero;
    float acc;
    bool any;
    // Written out with constant indices (avr-gcc 5 does not unroll at -Os): a bit test is
    // then one instruction, where a loop's variable shift is a loop of its own.
#define BBRIG_PHI(i, j)                                                                  \
  if (!(zero & (1u << (4 * i + j)))) {                                                   \
    float t = (one & (1u << (4 * i + j))) ? xh[j] : g.phi[i][j] * xh[j];                 \
    acc = any ? acc + t : t;                                                             \
    any = true;                                                                          \
  }
#define BBRIG_ROW(i)                                                                     \
  acc = 0.0f;                                                                            \
  any = false;                                                                           \
  BBRIG_PHI(i, 0) BBRIG_PHI(i, 1) BBRIG_PHI(i, 2) BBRIG_PHI(i, 3)                        \
  if (!(gzero & (1u << i))) {                                                            \
    float t = g.gam[i] * u_prev_;                                                        \
    acc = any ? acc + t : t;                                                             \
  }                                                                                      \
  xb_[i] = acc;
    BBRIG_ROW(0)
    BBRIG_ROW(1)
    BBRIG_ROW(2)
    BBRIG_ROW(3)
#undef BBRIG_ROW
#undef BBRIG_PHI
    predicted_ = true;
  }

  // One control period of the observer with measured x_m (m), th_m (rad).
  void observe(float x_m, float th_m, const ObserverGains& g) {
    if (fresh_) {
      x = x_m;
      xd = 0.0f;
      th = th_m;
      thd = 0.0f;
      fresh_ = false;
      return;
    }
    predict(g);
    predicted_ = false;
    float e0 = x_m - xb_[0];
    float e1 = th_m - xb_[2];
    float out[4];
    uint8_t zero = g.l_zero;
    for (uint8_t i = 0; i < 4; ++i) {
      float acc = xb_[i];
      if (!(zero & 1u)) acc = acc + g.l[i][0] * e0;
      if (!(zero & 2u)) acc = acc + g.l[i][1] * e1;
      zero >>= 2;
      out[i] = acc;
    }
    x = out[0];
    xd = out[1];
    th = out[2];
    thd = out[3];
  }

  // The voltage applied in this period (V, 0 when the motor is off): the observer's input.
  void applied(float u) { u_prev_ = u; }

  float x, xd, th, thd;

 private:
  float xb_[4];
  float u_prev_;
  bool fresh_;
  bool predicted_;
};

// Gains of u = Nbar*r - K*x^ (V/m, V s/m, V/rad, V s/rad; Nbar in V/m).
struct Gains {
  float k[4];
  float nbar;
};

// Closed-loop control voltage (V), before the integral term: nbar_ref = Nbar * r (V).
inline float control_law(float nbar_ref, const Gains& g, const Estimator& e) {
  return nbar_ref - (g.k[0] * e.x + g.k[1] * e.xd + g.k[2] * e.th + g.k[3] * e.thd);
}

// Integral action (INT ON): the term u_I (V) added to the control law. After a driven step,
// u_I += KI*T*(r - x_m), held within +-LIM I (integrator clamping: the anti-windup). It is 0
// at START, so the first step drives the plain law's voltage (a bumpless start), and a KI
// changed while armed scales only what is added from then on (no jump either).
inline float integrate(float u_i, float ki_t, float ref_m, float x_m, float i_lim) {
  float v = u_i + ki_t * (ref_m - x_m);
  if (abs_le(v, i_lim)) return v;
  return sign_bit(v) ? -i_lim : i_lim;
}

// PWM counts per volt: 255 counts at 12 V (exactly 21.25, so one float multiply).
const float kPwmPerVolt = 255.0f / 12.0f;
// Volts per PWM count, the voltage a duty applies (the observer's input).
const float kVoltPerPwm = 12.0f / 255.0f;

// duty = min(255, round(|u| * 255/12)), halves up; NaN -> 0. For 0 <= a < 254.5 rounding
// halves up is round_i16's rounding (halves away from zero).
inline uint8_t pwm_duty(float u) {
  float a = fabsf(u) * kPwmPerVolt;
  if (!(float_bits(a) < float_bits(254.5f))) return (a == a) ? 255u : 0u;   // a >= 0
  return (uint8_t)round_i16(a);
}

// Direction pin level: high for u < 0.
inline bool pwm_reverse(float u) { return u < 0.0f; }

}  // namespace bbrig

#endif  // BBLAB_CONTROLLER_H
