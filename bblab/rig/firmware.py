# rig/firmware.py - the firmware core in Python: line reader, commands, control step, safety, frames
"""A Python port of the rig firmware's core, ``firmware/bblab_rig/rig_core.h``.

The simulated rig (:mod:`bblab.rig.simrig`) runs this port against the simulated plant,
so a session against the simulation follows the same rules as the Uno. It mirrors the
C++ ``bbrig::Core`` call for call::

    core = Core()
    replies = core.receive(data, now_us)      # C++: core.rx(byte, now_us) per byte
    if core.due(now_us):                      # fixed-rate scheduler, counts late starts
        out = core.step(now_us, adc, echo_us) # out.duty / out.reverse drive the motor
        if out.frame is not None:             # send it, then
            core.frame_sent()
        core.step_done(duration_us)           # longest step, overruns

Arithmetic is in 32-bit floats (``numpy.float32``), as on the AVR and in the host build
of the core, with the same order of operations, so that the port and the host-compiled
core give the same replies, PWM and frame bytes (``tests/test_rig_firmware_port.py``
checks this through ``tests/firmware/core_repl.cpp``). The signal path, from sensor counts
through the estimator, the control law and integral action to the PWM duty, is
:mod:`bblab.rig.firmware_control`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import protocol as P
from .firmware_control import (
    Estimator,
    ObserverGains,
    applied_voltage,
    control_law,
    echo_to_x,
    f32,
    integrate,
    pwm_duty,
    round_i16,
    tilt_angle,
)
from .protocol import ErrorCode, Flag

__all__ = [
    "TOO_LONG",
    "Core",
    "Estimator",
    "LineReader",
    "ObserverGains",
    "Settings",
    "Stats",
    "StepOut",
    "control_law",
    "echo_to_x",
    "pwm_duty",
    "round_i16",
    "tilt_angle",
]

_E4, _E3, _EM3 = f32(1.0e4), f32(1.0e3), f32(1.0e-3)
_PERIOD_S = f32(0.01)


# --- line assembly (parser.h LineReader) -----------------------------------------------------

class _TooLong:
    __slots__ = ()

    def __repr__(self):
        return "<TOO_LONG>"


TOO_LONG = _TooLong()
"""Returned by :meth:`LineReader.push` for a line longer than 40 characters."""


class LineReader:
    """Assemble received bytes into command lines (``parser.h`` ``LineReader``).

    A line ends with ``\\n``; one ``\\r`` right before it is dropped; any other byte is
    part of the line. A line of more than 40 characters is reported as :data:`TOO_LONG`
    when its ``\\n`` arrives.

    Examples
    --------
    >>> r = LineReader()
    >>> [r.push(b) for b in b"HB\\r\\n"][-1]
    b'HB'
    >>> [r.push(b) for b in b"A" * 41 + b"\\n"][-1]
    <TOO_LONG>
    """

    def __init__(self):
        self._buf = bytearray()
        self._overflow = False

    def clear(self):
        """Drop a partial line."""
        self._buf.clear()
        self._overflow = False

    def push(self, byte):
        """Feed one byte; return None, or the line it ended (bytes, or :data:`TOO_LONG`)."""
        if byte != 0x0A:
            if len(self._buf) < P.MAX_LINE + 1:     # room for 40 characters and a '\r'
                self._buf.append(byte)
            else:
                self._overflow = True
            return None
        line = bytes(self._buf)
        if line.endswith(b"\r"):
            line = line[:-1]
        too_long = self._overflow or len(line) > P.MAX_LINE
        self.clear()
        return TOO_LONG if too_long else line


# --- settings, counters -----------------------------------------------------------------------

class Settings:
    """What the host can set, with PROTOCOL.md's reset defaults (float32 where C++ has float).

    Attributes: ``k`` (4 gains), ``nbar``, ``ref_m``, ``volt_v``, ``v_lim``, ``th_lim``,
    ``alpha`` (float32); ``wdg_ms``, ``echo_max_us``, ``cal_tilt_mv``, ``cal_ping_mm``,
    ``tel_n`` (int); ``mode`` (``"IDLE"``, ``"CL"`` or ``"OL"``). v1.2: ``est`` (``"FD"``
    or ``"OBS"``), ``integral`` (bool), ``ki``, ``ki_t`` (KI·T), ``i_lim`` (float32) and
    ``obs`` (:class:`~bblab.rig.firmware_control.ObserverGains`).
    """

    def __init__(self):
        self.k = [f32(0.0)] * 4
        self.nbar = self.ref_m = self.volt_v = f32(0.0)
        self.v_lim, self.th_lim, self.alpha = f32(12.0), f32(1.0), f32(0.5)
        self.wdg_ms, self.echo_max_us = 250, 6000
        self.cal_tilt_mv, self.cal_ping_mm = 2400, 500
        self.tel_n = 0
        self.mode = "IDLE"
        self.est, self.integral = "FD", False
        self.ki = self.ki_t = f32(0.0)
        self.i_lim = f32(3.0)
        self.obs = ObserverGains()


@dataclass
class Stats:
    """The ``STAT`` counters: overruns, longest step (µs), ``ERR`` lines, frames sent."""

    ovr: int = 0
    maxus: int = 0
    rxerr: int = 0
    frames: int = 0


@dataclass(frozen=True)
class StepOut:
    """What one control step decided (``rig_core.h`` ``StepOut``).

    Attributes
    ----------
    duty : int
        PWM 0 … 255 (0 whenever the motor is off).
    reverse : bool
        Direction pin (high for u < 0).
    u : float
        Applied voltage (V); 0 when off.
    flags : int
        Status bits of this step.
    fault : int
        The fault flag that tripped in this step, or 0.
    frame : bytes or None
        The telemetry frame due this step (54 bytes), if any.
    """

    duty: int
    reverse: bool
    u: float
    flags: int
    fault: int
    frame: bytes | None


# --- the core --------------------------------------------------------------------------------

class Core:
    """The rig logic behind one object: commands in, replies out, one control step a period.

    Examples
    --------
    >>> core = Core()
    >>> core.receive(b"MODE OL\\nVOLT 1.5\\nSTART\\nTEL 1\\n", now_us=0)
    b'OK\\nOK\\nOK\\nOK\\n'
    >>> out = core.step(10000, adc=491, echo_us=2903)
    >>> out.duty, out.reverse, P.flag_names(out.flags), len(out.frame)
    (32, False, ['ARMED', 'OL'], 54)
    >>> out = core.step(260001, adc=491, echo_us=2903)   # 260 ms without a host message
    >>> out.duty, P.flag_names(out.fault)
    (0, ['WDG'])
    """

    def __init__(self):
        self.reset()

    def reset(self):
        """Everything back to its power-on state; returns the ``READY`` line (bytes)."""
        self.s = Settings()
        self.stats = Stats()
        self.lines = LineReader()
        self.tx = bytearray()
        self.est = Estimator()
        self.u_i = f32(0.0)
        self.armed = False
        self.faults = 0
        self.last_rx_us = 0
        self.seq = 0
        self._tel_count = 0
        self._ovr_pending = False
        self._step_late = False
        self._sched_started = False
        self._next_due_us = 0
        return self.ready_line()

    @staticmethod
    def ready_line():
        """``b"READY proto=1 fw=1.1.0 minor=2\\n"``."""
        return (P.version_line("READY") + "\n").encode("ascii")

    # -- host side ---------------------------------------------------------------------------
    def rx(self, byte, now_us):
        """Feed one received byte at board time ``now_us`` (µs).

        Returns True when it completed a line; then exactly one reply line was appended
        to :attr:`tx`.
        """
        line = self.lines.push(byte)
        if line is None:
            return False
        if line is TOO_LONG:
            self._reply_err(P.CommandError(ErrorCode.TOO_LONG))
            return True
        try:
            cmd = P.parse_command(line)
        except P.CommandError as e:
            if e.code == ErrorCode.RANGE:
                self.last_rx_us = int(now_us) & 0xFFFFFFFF
            self._reply_err(e)
            return True
        self.last_rx_us = int(now_us) & 0xFFFFFFFF   # parsed: valid, even if refused below
        self._apply(cmd)
        return True

    def receive(self, data, now_us):
        """Feed bytes at board time ``now_us``; return (and clear) the queued reply bytes."""
        for b in bytes(data):
            self.rx(b, now_us)
        out = bytes(self.tx)
        self.tx.clear()
        return out

    def _reply(self, text):
        self.tx += text.encode("ascii") + b"\n"

    def _reply_err(self, err):
        self.stats.rxerr += 1
        self._reply(err.reply())

    def _apply(self, cmd):
        s, key, a = self.s, cmd.key, cmd.args
        if key == "VER":
            return self._reply(P.version_line("VER"))
        if key == "STAT":
            st = self.stats
            return self._reply(f"STAT ovr={st.ovr} maxus={st.maxus} rxerr={st.rxerr} "
                               f"frames={st.frames}")
        if key == "CTRL":
            return self._reply(f"CTRL est={s.est} int={'ON' if s.integral else 'OFF'} "
                               f"ui={round_i16(self.u_i * _E3)}")
        if key in ("MODE", "EST", "INT") or key.startswith("OBS "):
            if self.armed:        # the loop's structure is fixed while armed; gains are not
                return self._reply_err(P.CommandError(ErrorCode.STATE, "armed"))
            if key == "MODE":
                s.mode = a[0]
            elif key == "EST":
                s.est = a[0]
                self.est.restart()
            elif key == "INT":
                s.integral = a[0] == "ON"
                self.u_i = f32(0.0)
            else:
                s.obs.set(key[4:], a[:-1] if len(a) == 3 else a[0], a[-1])
        elif key == "KI":
            s.ki = f32(a[0])
            s.ki_t = s.ki * _PERIOD_S
        elif key == "LIM I":
            s.i_lim = f32(a[0])
        elif key == "K":
            s.k = [f32(v) for v in a]
        elif key == "NBAR":
            s.nbar = f32(a[0])
        elif key == "REF":
            s.ref_m = f32(a[0])
        elif key == "VOLT":
            s.volt_v = f32(a[0])
        elif key == "FILT":
            s.alpha = f32(a[0])
        elif key == "LIM V":
            s.v_lim = f32(a[0])
        elif key == "LIM TH":
            s.th_lim = f32(a[0])
        elif key == "LIM WDG":
            s.wdg_ms = a[0]
        elif key == "LIM ECHO":
            s.echo_max_us = a[0]
        elif key == "CAL TILT":
            s.cal_tilt_mv = a[0]
        elif key == "CAL PING":
            s.cal_ping_mm = a[0]
        elif key == "TEL":
            s.tel_n = a[0]
            self._tel_count = 0
        elif key == "START":
            if self.armed:
                return self._reply_err(P.CommandError(ErrorCode.STATE, "not idle"))
            if s.mode == "IDLE":
                return self._reply_err(P.CommandError(ErrorCode.STATE, "mode idle"))
            if s.est == "OBS" and not s.obs.loaded():
                return self._reply_err(P.CommandError(ErrorCode.STATE, "no observer"))
            self.faults = 0
            self.armed = True
            self.est.restart()
            self.u_i = f32(0.0)             # bumpless start: the first step drives the plain law
        elif key == "STOP":
            self.armed = False
            self.faults = 0
            s.mode = "IDLE"
            self.u_i = f32(0.0)
        return self._reply("OK")            # HB, and every accepted setting

    # -- control side ------------------------------------------------------------------------
    def due(self, now_us):
        """Fixed-rate scheduler: whether a step is due at ``now_us`` (µs).

        A step that starts more than one period late counts an overrun and restarts the
        schedule from now.
        """
        now_us = int(now_us) & 0xFFFFFFFF
        if not self._sched_started:
            self._sched_started = True
            self._next_due_us = now_us
        late = (now_us - self._next_due_us) & 0xFFFFFFFF
        if late >= 0x80000000:
            return False
        self._step_late = late > P.PERIOD_US
        if self._step_late:
            self.stats.ovr += 1
            self._ovr_pending = True
            self._next_due_us = (now_us + P.PERIOD_US) & 0xFFFFFFFF
        else:
            self._next_due_us = (self._next_due_us + P.PERIOD_US) & 0xFFFFFFFF
        return True

    def prepare(self):
        """The observer's prediction for the next step, ahead of it (``Core::prepare``; the
        sketch calls it while the ADC converts). Optional: :meth:`step` does it otherwise."""
        if self.s.est == "OBS":
            self.est.predict(self.s.obs)

    def step(self, now_us, adc, echo_us):
        """One control period (``Core::step``: ``control()`` and ``report()``).

        Parameters
        ----------
        now_us : int
            Board time at the start of the step (µs).
        adc : int
            Raw tilt ADC (counts, 0 … 1023).
        echo_us : int
            PING echo of the previous trigger (µs, round trip; 0 = none).

        Returns
        -------
        StepOut
        """
        s = self.s
        now_us = int(now_us) & 0xFFFFFFFF
        adc, echo_us = int(adc) & 0xFFFF, int(echo_us) & 0xFFFF
        with np.errstate(all="ignore"):
            x_m = echo_to_x(echo_us, f32(s.cal_ping_mm) * _EM3)
            th_m = tilt_angle(adc, s.cal_tilt_mv)
            if s.est == "OBS":
                self.est.observe(x_m, th_m, s.obs)
            else:
                self.est.update(x_m, th_m, s.alpha)
            u = f32(0.0)
            integrating = False
            if s.mode == "CL":
                u = control_law(s.k, s.nbar, s.ref_m, self.est)
                if s.integral:
                    u = u + self.u_i
                    integrating = True
            elif s.mode == "OL":
                u = s.volt_v
            fault = 0
            if self.armed:
                if ((now_us - self.last_rx_us) & 0xFFFFFFFF) > s.wdg_ms * 1000:
                    fault = Flag.WDG
                elif echo_us < P.ECHO_MIN_US or echo_us > s.echo_max_us:
                    fault = Flag.BALL
                elif not abs(th_m) <= s.th_lim:
                    fault = Flag.ANGLE
                elif not abs(u) <= s.v_lim:
                    fault = Flag.VLIM
                if fault:
                    self.faults |= int(fault)
                    self.armed = False             # motor off in this same period
            if not self.armed:
                u = f32(0.0)
            duty = pwm_duty(u) if self.armed else 0
            reverse = bool(self.armed and u < 0.0)
            flags = self.flags()
            if s.est == "OBS":              # the voltage the PWM applies: the observer's input
                self.est.applied(applied_voltage(duty, reverse))
            if integrating and self.armed:
                self.u_i = integrate(self.u_i, s.ki_t, s.ref_m, x_m, s.i_lim)
            frame = None
            if s.tel_n != 0:
                self._tel_count += 1
                if self._tel_count >= s.tel_n:
                    self._tel_count = 0
                    e = self.est
                    frame = P.Frame(
                        seq=self.seq, t_us=now_us, adc=adc, echo_us=echo_us,
                        xm=round_i16(x_m * _E4), thm=round_i16(th_m * _E4),
                        x=round_i16(e.x * _E4), xd=round_i16(e.xd * _E4),
                        th=round_i16(e.th * _E4), thd=round_i16(e.thd * _E3),
                        u=round_i16(u * _E3), flags=flags).encode()
                    self.seq = (self.seq + 1) & 0xFFFF
                    self._ovr_pending = False      # reported in this frame
        return StepOut(duty, reverse, float(u), flags, int(fault), frame)

    def frame_sent(self):
        """The caller sent the step's frame (it may skip one that would not fit the UART)."""
        self.stats.frames += 1

    def step_done(self, duration_us):
        """The step that began at the last :meth:`due` took ``duration_us`` (µs) in all."""
        duration_us = int(duration_us)
        self.stats.maxus = max(self.stats.maxus, duration_us)
        if duration_us > P.PERIOD_US:
            if not self._step_late:
                self.stats.ovr += 1                # one overrun per step
            self._ovr_pending = True

    def flags(self):
        """The status bits now (faults, OVR pending, ARMED, mode)."""
        f = self.faults
        if self._ovr_pending:
            f |= Flag.OVR
        if self.armed:
            f |= Flag.ARMED
        if self.s.mode == "CL":
            f |= Flag.CL
        elif self.s.mode == "OL":
            f |= Flag.OL
        return int(f)
