// rig_core.h - the whole rig logic behind one object: commands in, replies out, one control
// step per period, telemetry frames. The sketch (bblab_rig.ino), the host tests and the
// firmware-in-the-loop runs all drive this same code; it knows nothing of pins or the UART.
//
//   Core core;
//   core.rx(byte, now_us);            // every received byte; replies queue in core.tx()
//   if (core.due(now_us)) {           // fixed-rate scheduler, counts late starts
//     core.prepare();                 // optional: the observer's prediction, e.g. while
//                                     // the ADC converts (control() does it otherwise)
//     core.control(now_us, adc, echo_us, &out);   // out.duty/out.reverse drive the motor
//     core.step_done(duration_us);    // longest step, overruns
//     core.report(&out);              // the step's telemetry frame as text, into tx()
//   }
// (core.step() is control() and report() in one call.)
//   drain core.tx() into the UART as far as it has room: replies and frames, in order.
//
// Replies and telemetry frames share one byte queue, so a frame can never land inside a
// half-sent reply; a frame that does not fit the queue whole is skipped (its seq is used).
//
// Protocol: firmware/PROTOCOL.md (version 1.2).
#ifndef BBLAB_RIG_CORE_H
#define BBLAB_RIG_CORE_H

#include <stdint.h>

#include "controller.h"
#include "convert.h"
#include "frame.h"
#include "parser.h"
#include "protocol.h"
#include "safety.h"
#include "settings.h"
#include "txqueue.h"

namespace bbrig {

// Reply/frame queue: a frame (54) plus the longest reply (72), with room to spare.
const uint8_t kTxQueue = 160;

class Core {
 public:
  Core() { reset(); }

  // Everything back to its state after a board reset.
  void reset() {
    s_.set_defaults();
    stats_.ovr = stats_.maxus = stats_.rxerr = stats_.frames = 0;
    lines_.clear();
    tx_.clear();
    est_.restart();
    u_i_ = 0.0f;
    armed_ = false;
    faults_ = 0;
    last_rx_us_ = 0;
    seq_ = 0;
    tel_count_ = 0;
    ovr_pending_ = false;
    step_late_ = false;
    sched_started_ = false;
    next_due_us_ = 0;
  }

  // ---- host side --------------------------------------------------------------------

  // Feed one received byte at board time now_us. When it completes a line, exactly one
  // reply line is queued in tx(); returns true then. Call only while can_rx().
  bool rx(uint8_t byte, uint32_t now_us) {
    if (!lines_.push(byte)) return false;
    if (lines_.too_long()) {
      reply_err(kErrTooLong);
      return true;
    }
    Command c = parse_command(lines_.line(), lines_.length());
    if (c.err == kErrUnknown || c.err == kErrBadArg) {
      reply_err(c.err);
      return true;
    }
    last_rx_us_ = now_us;   // parsed: a valid host message, even if refused below
    if (c.err != kOk) {
      reply_err(c.err);
      return true;
    }
    apply(c);
    return true;
  }

  // True when the reply queue has room for the longest reply (back-pressure for the UART).
  bool can_rx() const { return tx_.space() >= kMaxReply; }

  // Queued reply and frame bytes, for the caller to drain (front()/pop()).
  TxQueue<kTxQueue>& tx() { return tx_; }

  // ---- control side -----------------------------------------------------------------

  // Fixed-rate scheduler: true when a control step is due at now_us. A step that starts
  // more than one period late counts an overrun and restarts the schedule from now.
  bool due(uint32_t now_us) {
    if (!sched_started_) {
      sched_started_ = true;
      next_due_us_ = now_us;
    }
    uint32_t late = now_us - next_due_us_;
    if ((int32_t)late < 0) return false;
    step_late_ = late > kPeriodUs;
    if (step_late_) {
      ++stats_.ovr;
      ovr_pending_ = true;
      next_due_us_ = now_us + kPeriodUs;
    } else {
      next_due_us_ += kPeriodUs;
    }
    return true;
  }

  // The part of the next step that needs no sensor reading (the observer's prediction);
  // optional, step() does it when it was not called.
  void prepare() {
    if (s_.est == kEstObs) est_.predict(s_.obs);
  }

  // One control period, control() and report() in one call.
  void step(uint32_t now_us, uint16_t adc, uint16_t echo_us, StepOut* out) {
    control(now_us, adc, echo_us, out);
    report(out);
  }

  // The control of one period: board time now_us (µs), raw tilt ADC (counts), PING echo of
  // the previous trigger (µs, 0 = none). Decides the motor output and, when a frame is due,
  // its values (report() writes it).
  void control(uint32_t now_us, uint16_t adc, uint16_t echo_us, StepOut* out) {
    float x_m = echo_to_x(echo_us, s_.ping_m);
    float th_m = tilt_angle(adc, s_.tilt_mv);
    if (s_.est == kEstObs) {
      est_.observe(x_m, th_m, s_.obs);
    } else {
      est_.update(x_m, th_m, s_.alpha, s_.fd_b);
    }

    float u = 0.0f;
    bool integrating = false;
    if (s_.mode == kModeClosedLoop) {
      u = control_law(s_.nbar_ref, s_.gains, est_);
      if (s_.integral) {
        u = u + u_i_;
        integrating = true;
      }
    } else if (s_.mode == kModeOpenLoop) {
      u = s_.volt_v;
    }

    out->fault = 0;
    if (armed_) {
      SafetyInputs in;
      in.since_rx_us = now_us - last_rx_us_;
      in.wdg_ms = s_.wdg_ms;
      in.echo_us = echo_us;
      in.echo_max_us = s_.echo_max_us;
      in.th_meas = th_m;
      in.th_lim = s_.th_lim;
      in.u = u;
      in.v_lim = s_.v_lim;
      out->fault = check_safety(in);
      if (out->fault) {
        faults_ |= out->fault;
        armed_ = false;   // motor off in this same period
      }
    }
    if (!armed_) u = 0.0f;
    out->u = u;
    out->duty = armed_ ? pwm_duty(u) : (uint8_t)0;
    out->reverse = armed_ && pwm_reverse(u);
    out->flags = flags();
    if (s_.est == kEstObs) {   // the voltage the PWM applies: the observer's next input
      float ua = (float)out->duty * kVoltPerPwm;
      est_.applied(out->reverse ? -ua : ua);
    }
    if (integrating && armed_) u_i_ = integrate(u_i_, s_.ki_t, s_.ref_m, x_m, s_.i_lim);

    out->has_frame = false;
    out->frame_queued = false;
    out->frame = frame_;
    if (s_.tel_n != 0 && ++tel_count_ >= s_.tel_n) {
      tel_count_ = 0;
      Frame& f = pending_;
      f.seq = seq_++;
      f.t_us = now_us;
      f.adc = adc;
      f.echo_us = echo_us;
      f.xm = wire_x(x_m);
      f.thm = wire_th(th_m);
      // x^ and theta^ are the measurements here; skip converting the same float twice.
      bool fd = s_.est == kEstFd;
      f.x = fd ? f.xm : wire_x(est_.x);
      f.xd = wire_xd(est_.xd);
      f.th = fd ? f.thm : wire_th(est_.th);
      f.thd = wire_thd(est_.thd);
      f.u = wire_u(u);
      f.flags = out->flags;
      out->has_frame = true;
      ovr_pending_ = false;   // reported in this frame
    }
  }

  // The frame of the last control() (if one was due) as text into tx(), whole or not at all
  // (skipped when it does not fit: its seq is used anyway). The sketch calls it after the
  // motor is driven; nothing may reach rx() in between. Kept out of line, so that firmware
  // in the loop can time it on its own (fil_harness --step-symbol report).
#if defined(__GNUC__)
  __attribute__((noinline))
#endif
  void report(StepOut* out) {
    if (!out->has_frame) return;
    char* dst = tx_.tail_run(kFrameLen);   // straight into the queue when it fits in one
    if (dst != nullptr) {                  // piece (it does when the queue is empty)
      encode_frame(pending_, dst);
      tx_.commit(kFrameLen);
      out->frame = dst;
      out->frame_queued = true;
    } else {
      encode_frame(pending_, frame_);
      out->frame_queued = tx_.push(frame_, kFrameLen);
    }
    if (out->frame_queued) ++stats_.frames;
  }

  // The step that began at the last due() took duration_us in all.
  void step_done(uint32_t duration_us) {
    if (duration_us > stats_.maxus) stats_.maxus = duration_us;
    if (duration_us > kPeriodUs) {
      if (!step_late_) ++stats_.ovr;   // one overrun per step
      ovr_pending_ = true;
    }
  }

  // ---- introspection (tests, diagnostics) -----------------------------------------------
  const Settings& settings() const { return s_; }
  const Stats& stats() const { return stats_; }
  const Estimator& estimate() const { return est_; }
  float integral_term() const { return u_i_; }
  bool armed() const { return armed_; }
  uint8_t faults() const { return faults_; }
  uint8_t flags() const {
    uint8_t f = faults_;
    if (ovr_pending_) f |= kFlagOvr;
    if (armed_) f |= kFlagArmed;
    if (s_.mode == kModeClosedLoop) f |= kFlagCl;
    if (s_.mode == kModeOpenLoop) f |= kFlagOl;
    return f;
  }

  // Startup banner "READY proto=1 fw=1.1.0 minor=2\n" into buf (>= 40 bytes); returns its
  // length.
  static uint8_t ready_line(char* buf) {
    char* p = put_str(buf, "READY");
    p = put_str(p, kVersionTail);
    *p++ = '\n';
    return (uint8_t)(p - buf);
  }

 private:
  void reply(const char* text) {
    char buf[kMaxReply];
    char* p = put_str(buf, text);
    *p++ = '\n';
    tx_.push(buf, (uint8_t)(p - buf));
  }

  void reply_err(uint8_t code) {
    ++stats_.rxerr;
    reply(err_text(code));
  }

  void reply_state_err(const char* text) {
    ++stats_.rxerr;
    reply(text);
  }

  void apply(const Command& c) {
    switch (c.id) {
      case kCmdVer: {
        char buf[kMaxReply];
        char* p = put_str(buf, "VER");
        p = put_str(p, kVersionTail);
        *p = '\0';
        reply(buf);
        return;
      }
      case kCmdStat: {
        char buf[kMaxReply];
        char* p = put_str(buf, "STAT ovr=");
        p = put_u32(p, stats_.ovr);
        p = put_str(p, " maxus=");
        p = put_u32(p, stats_.maxus);
        p = put_str(p, " rxerr=");
        p = put_u32(p, stats_.rxerr);
        p = put_str(p, " frames=");
        p = put_u32(p, stats_.frames);
        *p = '\0';
        reply(buf);
        return;
      }
      case kCmdCtrl: {   // v1.2: "CTRL est=FD|OBS int=OFF|ON ui=<mV>"
        char buf[kMaxReply];
        char* p = put_str(buf, s_.est == kEstObs ? "CTRL est=OBS" : "CTRL est=FD");
        p = put_str(p, s_.integral ? " int=ON ui=" : " int=OFF ui=");
        int16_t mv = wire_u(u_i_);
        if (mv < 0) *p++ = '-';
        p = put_u32(p, (uint32_t)(mv < 0 ? -(int32_t)mv : (int32_t)mv));
        *p = '\0';
        reply(buf);
        return;
      }
      case kCmdK:
        for (uint8_t k = 0; k < 4; ++k) s_.gains.k[k] = c.f[k];
        break;
      case kCmdNbar:
        s_.gains.nbar = c.f[0];
        s_.nbar_ref = s_.gains.nbar * s_.ref_m;
        break;
      case kCmdRef:
        s_.ref_m = c.f[0];
        s_.nbar_ref = s_.gains.nbar * s_.ref_m;
        break;
      case kCmdVolt: s_.volt_v = c.f[0]; break;
      case kCmdFilt:
        s_.alpha = c.f[0];
        s_.fd_b = (1.0f - s_.alpha) * kPeriodHz;
        break;
      case kCmdLimV: s_.v_lim = c.f[0]; break;
      case kCmdLimTh: s_.th_lim = c.f[0]; break;
      case kCmdLimWdg: s_.wdg_ms = (uint16_t)c.i; break;
      case kCmdLimEcho: s_.echo_max_us = (uint16_t)c.i; break;
      case kCmdCalTilt:
        s_.cal_tilt_mv = (uint16_t)c.i;
        s_.calibrated();
        break;
      case kCmdCalPing:
        s_.cal_ping_mm = (uint16_t)c.i;
        s_.calibrated();
        break;
      case kCmdTel:
        s_.tel_n = (uint8_t)c.i;
        tel_count_ = 0;
        break;
      case kCmdKi:
        s_.ki = c.f[0];
        s_.ki_t = c.f[0] * kPeriodS;
        break;
      case kCmdLimI: s_.i_lim = c.f[0]; break;
      case kCmdMode:
      case kCmdEst:
      case kCmdInt:
      case kCmdObsPhi:
      case kCmdObsGam:
      case kCmdObsL:
        if (armed_) {   // the loop's structure is fixed while armed; gains are not
          reply_state_err("ERR 5 armed");
          return;
        }
        if (c.id == kCmdMode) {
          s_.mode = c.mode;
        } else if (c.id == kCmdEst) {
          s_.est = c.mode;
          est_.restart();
        } else if (c.id == kCmdInt) {
          s_.integral = c.mode != 0;
          u_i_ = 0.0f;
        } else if (c.id == kCmdObsPhi) {
          s_.obs.set_phi((uint8_t)c.i, c.f[0]);
        } else if (c.id == kCmdObsGam) {
          s_.obs.set_gam((uint8_t)c.i, c.f[0]);
        } else {
          s_.obs.set_l((uint8_t)c.i, c.f[0]);
        }
        break;
      case kCmdStart:
        if (armed_) {
          reply_state_err("ERR 5 not idle");
          return;
        }
        if (s_.mode == kModeIdle) {
          reply_state_err("ERR 5 mode idle");
          return;
        }
        if (s_.est == kEstObs && !s_.obs.loaded()) {
          reply_state_err("ERR 5 no observer");
          return;
        }
        faults_ = 0;
        armed_ = true;
        est_.restart();
        u_i_ = 0.0f;   // bumpless start: the first step drives the plain law
        break;
      case kCmdStop:
        armed_ = false;
        faults_ = 0;
        s_.mode = kModeIdle;
        u_i_ = 0.0f;
        break;
      case kCmdHb:
      default:
        break;
    }
    reply("OK");
  }

  Settings s_;
  Stats stats_;
  LineReader lines_;
  TxQueue<kTxQueue> tx_;
  Estimator est_;
  float u_i_;   // integral term, V
  Frame pending_;   // the values of the frame control() decided, for report()
  char frame_[kFrameLen];
  uint32_t last_rx_us_;
  uint32_t next_due_us_;
  uint16_t seq_;
  uint8_t tel_count_;
  uint8_t faults_;
  bool armed_;
  bool ovr_pending_;
  bool step_late_;
  bool sched_started_;
};

}  // namespace bbrig

#endif  // BBLAB_RIG_CORE_H
