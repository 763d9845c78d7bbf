// settings.h - what a host can set (with the reset defaults), the STAT counters, and what one
// control step decided (PROTOCOL.md "Commands", "STAT"). Part of the core (rig_core.h).
#ifndef BBLAB_SETTINGS_H
#define BBLAB_SETTINGS_H

#include <stdint.h>

#include "controller.h"
#include "protocol.h"

namespace bbrig {

// Settings a host can change, with their reset defaults (PROTOCOL.md "Defaults").
struct Settings {
  Gains gains;            // K (4) and NBAR
  float ref_m;            // REF, m
  float nbar_ref;         // NBAR * REF, V (the law's feedforward, computed when either is set)
  float fd_b;             // (1 - FILT) / T, 1/s (computed when FILT is set)
  float volt_v;           // VOLT, V (open loop)
  float v_lim;            // LIM V, V
  float th_lim;           // LIM TH, rad
  float alpha;            // FILT
  uint16_t wdg_ms;        // LIM WDG, ms
  uint16_t echo_max_us;   // LIM ECHO, µs
  uint16_t cal_tilt_mv;   // CAL TILT, mV
  uint16_t cal_ping_mm;   // CAL PING, mm
  float ping_m;           // CAL PING in m, (float)mm * 1e-3 (computed once, not every step)
  float tilt_mv;          // CAL TILT as a float
  uint8_t tel_n;          // TEL
  uint8_t mode;           // MODE (Mode)
  // v1.2 controller modes
  uint8_t est;            // EST (Est)
  bool integral;          // INT ON
  float ki;               // KI, V/(m s)
  float ki_t;             // KI * T, V/m per period
  float i_lim;            // LIM I, V
  ObserverGains obs;      // OBS PHI/GAM/L

  void set_defaults() {
    for (uint8_t k = 0; k < 4; ++k) gains.k[k] = 0.0f;
    gains.nbar = 0.0f;
    ref_m = 0.0f;
    nbar_ref = 0.0f;
    volt_v = 0.0f;
    v_lim = 12.0f;
    th_lim = 1.0f;
    alpha = 0.5f;
    fd_b = (1.0f - alpha) * kPeriodHz;
    wdg_ms = 250;
    echo_max_us = 6000;
    cal_tilt_mv = 2400;
    cal_ping_mm = 500;
    calibrated();
    tel_n = 0;
    mode = kModeIdle;
    est = kEstFd;
    integral = false;
    ki = ki_t = 0.0f;
    i_lim = 3.0f;
    obs.clear();
  }

  void calibrated() {
    ping_m = (float)cal_ping_mm * 1.0e-3f;
    tilt_mv = (float)cal_tilt_mv;
  }
};

// Counters reported by STAT.
struct Stats {
  uint32_t ovr;      // loop overruns
  uint32_t maxus;    // longest control step, µs
  uint32_t rxerr;    // lines answered ERR
  uint32_t frames;   // frames sent (queued whole for the UART)
};

// What one control step decided.
struct StepOut {
  uint8_t duty;       // PWM 0..255 (0 whenever the motor is off)
  bool reverse;       // direction pin level (high for u < 0)
  float u;            // voltage applied, V (0 when off)
  uint8_t flags;      // status bits of this step
  uint8_t fault;      // the fault flag that tripped in this step, or 0
  bool has_frame;     // a telemetry frame was due: frame[0..kFrameLen)
  bool frame_queued;  // ... and went into tx() (false: skipped, no room)
  const char* frame;  // the frame's bytes (in the queue, or in the core when skipped): valid
                      // until the queue is drained or written to
};

}  // namespace bbrig

#endif  // BBLAB_SETTINGS_H
