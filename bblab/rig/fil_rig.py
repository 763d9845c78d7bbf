# rig/fil_rig.py - firmware in the loop: the compiled sketch in lockstep with the simulated plant
"""The compiled Uno sketch in simavr, in lockstep with :class:`bblab.simulate.Plant`.

:class:`FirmwareRig` closes the loop one step of at most 1 ms at a time:

    plant state → tilt mV, PING echo µs ─► harness (AVR runs n µs) ─► PWM averaged over the step, DIR ─► volts → plant

It is the simulated rig's loop (:class:`bblab.rig.simrig.SimRig`) with the real binary in
place of the Python port: the same plant (:func:`bblab.rig.simrig.rig_plant`), the same
sensor noise drawn in the same order (one draw per control period), the same
disturbances (:mod:`bblab.rig.disturbing`). What differs is what the chip does: its PWM acts
from the cycle the sketch writes it (the harness averages the duty over each step, so a
duty written 0.84 ms into a period acts from then), its ADC rounds as the datasheet says, it
times the echo with an interrupt. Steps are aligned to the control period (a step ends just
before each control step begins), so the sensors are read at the period's start, as on the
simulated rig.

Either serve it (:meth:`~FirmwareRig.start`, then ``bblab.rig.Rig.connect(fr.port)`` on
the pty, paced to real time and never ahead of what the host has read), or script it
deterministically (:meth:`~FirmwareRig.command`, :meth:`~FirmwareRig.advance`).
"""

from __future__ import annotations

import collections
import math
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from ..simulate import blocks as _blocks
from ..simulate import sensors as _sensors
from .disturbing import RigDisturbance
from .fil_build import FilUnavailable, build_firmware, firmware_dir, sketch_pins
from .fil_harness import STEP_US, Harness, HarnessError
from .frame import Flag, Frame, FrameError
from .link import HOST_AHEAD_BYTES, PERIOD_US, WATCHDOG_GRACE_S
from .simrig import NOISE_THETA_RAD, NOISE_X_M, rig_plant

__all__ = [
    "HOST_AHEAD_BYTES",
    "WATCHDOG_GRACE_S",
    "FirmwareRig",
    "HostDialogue",
]

_ALIGN_US = 100       # a step ends this long before the next control step is due
_ALIGN_SLACK_US = 80  # ... give or take this much, before the next step is shortened
TRACE_LEN = 8000      # events kept in FirmwareRig.trace (about a minute of a served session)


class HostDialogue:
    """What a board owes its host, read from the bytes both ways (the firmware's state is
    inside the AVR): the banner after a reset until ``READY`` arrives, one reply per host
    line (PROTOCOL.md: every line gets exactly one), and telemetry once a ``TEL n`` (n ≥ 1)
    was answered ``OK``.

    Parameters
    ----------
    clear_on_ready : bool
        Forget the lines asked before a ``READY``: right for lines counted when written
        (:class:`~bblab.rig.fil_link.FilBoard`), since a reset loses what is in flight; lines
        counted as they reach the UART (the served pty, from the harness's tap) are all
        answered, so False there (a reset there starts a fresh dialogue instead).

    Examples
    --------
    >>> d = HostDialogue(); d.board(b"READY proto=1 fw=1.0.0\\n"); d.owes
    False
    >>> d.host(b"TEL 1\\n"); d.owes, d.board(b"OK\\n"), d.tel_n
    (True, None, 1)
    """

    def __init__(self, clear_on_ready=True):
        self.clear_on_ready = bool(clear_on_ready)
        self.reset()

    def reset(self):
        """A reset of the board: its banner is due, nothing asked, telemetry off."""
        self.booting = True
        self.asked = collections.deque()     # host lines not answered yet
        self._host = bytearray()              # host bytes after the last '\n'
        self._line = bytearray()              # board bytes after the last '\n'
        self.tel_n = 0
        self.wdg_ms = 250                     # LIM WDG, as last answered OK (PROTOCOL.md)

    @property
    def owes(self):
        """Whether running on brings output the host waits for."""
        return self.booting or bool(self.asked) or self.tel_n > 0

    def host(self, data):
        """Host bytes: each line they complete is owed a reply."""
        self._host += data
        *lines, rest = bytes(self._host).split(b"\n")
        self._host = bytearray(rest)
        self.asked.extend(line.rstrip(b"\r") for line in lines)

    def board(self, data):
        """Board bytes: the banner, replies (matched to the lines in order), frames."""
        self._line += data
        while (i := self._line.find(b"\n")) >= 0:
            line = bytes(self._line[:i]).rstrip(b"\r")
            del self._line[:i + 1]
            if line.startswith(b"T"):
                continue
            if line.startswith(b"READY"):        # booted (or reset itself): a fresh dialogue
                self.booting = False
                if self.clear_on_ready:
                    self.asked.clear()
                self.tel_n = 0
                continue
            asked = self.asked.popleft() if self.asked else b""
            word, _, arg = asked.partition(b" ")
            if word == b"TEL" and line == b"OK" and arg.isdigit():
                self.tel_n = int(arg)
            elif asked.startswith(b"LIM WDG ") and line == b"OK" and asked[8:].isdigit():
                self.wdg_ms = int(asked[8:])


class FirmwareRig:
    """The rig's firmware in simavr, in lockstep with :class:`bblab.simulate.Plant`.

    Every :data:`STEP_US` (shorter once a period, to end just before the next control step)
    the plant's state becomes the sensor inputs (tilt-sensor mV from
    :class:`bblab.simulate.sensors.TiltSensor`, PING echo µs from
    :class:`bblab.simulate.sensors.Ping`, none once the spool is off the beam), the AVR runs
    that long, and the PWM it put on the motor pins over those cycles, averaged, becomes the
    plant's voltage for the same step, ±duty/255 · ``supply_v``.

    Parameters
    ----------
    elf : str or Path, optional
        The Uno firmware (default ``firmware/build/bblab_rig.elf``, rebuilt by ``make`` if the sketch changed).
    seed : int
        Seed of the sensor-noise generator (``numpy.random.default_rng``).
    x0 : sequence of 4 float, optional
        Initial plant state [x (m), ẋ (m/s), θ (rad), θ̇ (rad/s)]; default at rest at 0.
    plant : bblab.simulate.Plant, optional
        Default :func:`bblab.rig.simrig.rig_plant` ``(params, variant, plant_options)``, the
        simulated rig's plant.
    params, variant, plant_options
        For the default plant.
    tilt : bblab.simulate.sensors.TiltSensor, optional
    ping : bblab.simulate.sensors.Ping, optional
    supply_v : float
        Motor supply (V): full duty applies this voltage (the report's 12 V).
    noise_x_m, noise_theta_rad : float
        Sensor noise standard deviations (m, rad), as the simulated rig's (same defaults,
        same seeded stream, one draw of each per control period in the same order).
    tilt_noise_mv : float
        More Gaussian noise on the tilt-sensor output (mV), default 0, from its own stream.
    disturb : bblab.simulate.disturb.Disturbances or str or dict, optional
        Disturbances and faults, as on the simulated rig (:mod:`bblab.rig.disturbing`).
    align : bool
        End a step just before each control step (the timing probe's period), so the sensors
        are read at the period's start; False: fixed 1 ms steps.
    link : str or Path, optional
        Also make this symlink to the pty (removed at close).
    pins : dict, optional
        Harness pin options (default: the reference sketch's ``pins.h``).
    pty : bool
        Serve the UART on a pty (:attr:`port`).
    record : bool
        Keep the per-step history (:meth:`history`).
    sim_tag : str or None
        What the board says it is in the v1.1 ``sim=`` field of its ``READY``/``VER`` lines
        (PROTOCOL.md): ``"fil"`` by default, added by the harness to the host-facing bytes,
        so a host labels the data as simulated; the firmware itself prints the real rig's
        lines. None: the firmware's bytes unchanged.
    step_symbol : str, optional
        Also time every call of this firmware function (:class:`~bblab.rig.fil_harness.Harness`).

    Raises
    ------
    ValueError
        A non-positive ``supply_v`` or a negative ``tilt_noise_mv``.
    FilUnavailable
        simavr or the toolchain is missing.

    Examples
    --------
    >>> with FirmwareRig() as fr:                       # doctest: +SKIP
    ...     print(fr.command("VER"))
    ...     fr.advance(0.5)
    VER proto=1 fw=1.1.0 minor=2 sim=fil
    """

    def __init__(self, elf=None, *, seed=0, x0=None, plant=None, params=None, variant="published",
                 plant_options=None, tilt=None, ping=None, supply_v=12.0, tilt_noise_mv=0.0,
                 noise_x_m=NOISE_X_M, noise_theta_rad=NOISE_THETA_RAD, pins=None, pty=True,
                 record=True, sim_tag="fil", disturb=None, align=True, link=None,
                 step_symbol=None):
        if not (math.isfinite(supply_v) and supply_v > 0):
            raise ValueError(f"supply_v = {supply_v!r} is out of range; allowed: finite and > 0 (V)")
        for name, v, unit in (("tilt_noise_mv", tilt_noise_mv, "mV"), ("noise_x_m", noise_x_m, "m"),
                              ("noise_theta_rad", noise_theta_rad, "rad")):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v!r} is out of range; allowed: finite and >= 0 ({unit})")
        if elf is None:
            # make rebuilds what changed since the last build (about 0.1 s when nothing did):
            # a sketch edited since then never runs as its old binary
            default = firmware_dir() / "build" / "bblab_rig.elf"
            try:
                elf = build_firmware()
            except FilUnavailable as e:
                if not default.exists():
                    raise
                warnings.warn(f"could not rebuild the firmware ({e}); running the last build, "
                              f"{default}, which may be older than the sketch", stacklevel=2)
                elf = default
        self.elf = Path(elf)
        self.variant = variant
        if plant is None:
            plant, self.plant_options = rig_plant(params, variant, plant_options)
        else:
            self.plant_options = {"plant": "given"}
        self.plant = plant
        self.plant.reset(x0)
        self.seed, self.x0 = seed, x0
        self.noise_x_m, self.noise_theta_rad = float(noise_x_m), float(noise_theta_rad)
        self.disturb = RigDisturbance(disturb)
        self.align = bool(align)
        self.tilt = tilt if tilt is not None else _sensors.TiltSensor()
        self.ping = ping if ping is not None else _sensors.Ping()
        self.supply_v = float(supply_v)
        self.tilt_noise_mv = float(tilt_noise_mv)
        self.record = bool(record)
        self.echo_override = None     # int µs: replaces the PING echo (fault injection)
        self.tilt_override_mv = None  # float mV: replaces the tilt output
        self.lines = []               # (cycle, bytes) of every non-frame line the AVR sent
        self.frames = []              # (cycle, Frame) of every valid frame, as it arrived
        self.frame_steps = []         # the cycle its control step began (the probe's rise)
        self.bad_frames = 0
        self._rxbuf = bytearray()
        self._line_step = None        # the control step the line in _rxbuf came from
        self._hist = []
        self._u = 0.0
        self._lock = threading.RLock()
        self._thread = None
        self._stop = threading.Event()
        self.lag_s = 0.0
        self._hosts = self._resets = 0
        self._last_rx = 0             # cycle of the last host byte on the wire
        self._waited_rx = -1          # the _last_rx whose silence had its watchdog wait
        self._armed = False           # as the last frame says
        self.host_waits = 0           # times the served loop waited for its host
        self.host_wait_s = 0.0        # wall time it waited
        self.watchdog_waits = 0       # of those, waits for a host message the watchdog was due
        self.watchdog_expired = 0     # ... that ended unanswered after WATCHDOG_GRACE_S
        self.dialogue = HostDialogue(clear_on_ready=False)  # what the board owes, from the taps
        # (wall s, board s, event, detail) of the served loop: host bytes landing, frames,
        # holds and waits; what a failed lockstep test prints
        self.trace = collections.deque(maxlen=TRACE_LEN)
        self.harness = Harness(self.elf, pins=sketch_pins() if pins is None else pins, pty=pty,
                               tap=True, sim_tag=sim_tag, link=link, step_symbol=step_symbol)
        self._period_cycles = PERIOD_US * self.harness.freq_hz // 1_000_000
        self._restart_sensors()
        self.error = None

    # -- properties -----------------------------------------------------------------------------
    @property
    def port(self):
        """The pty to open with ``bblab.rig.Rig.connect`` or pyserial (str, or None)."""
        return self.harness.pty

    @property
    def time_s(self):
        """Simulated time since the AVR's reset (s)."""
        return self.harness.cycle / self.harness.freq_hz

    @property
    def u_volts(self):
        """The voltage the motor gets now (V)."""
        return self._u

    def reset(self):
        """Power-cycle everything, as a fresh :class:`FirmwareRig` would start: the AVR is reset
        (``R``; it boots and prints ``READY``), the plant goes back to ``x0``, the sensor
        noise is reseeded, the records and the motor voltage are cleared.

        Raises
        ------
        RuntimeError
            The rig is being served (:meth:`start`).
        """
        if self._thread is not None:
            raise RuntimeError("the rig is being served (start()); stop() it before reset()")
        with self._lock:
            self.harness.reset()
            self.plant.reset(self.x0)
            self._restart_sensors()
            self._u = 0.0
            self._rxbuf.clear()
            self.lines.clear()
            self.frames.clear()
            self.frame_steps.clear()
            self._hist.clear()
            self.bad_frames = 0

    # -- one step ---------------------------------------------------------------------------------
    def _restart_sensors(self):
        """A power-on: the noise streams from the seed, as the simulated rig's, no period yet."""
        noise_seq, _ = np.random.SeedSequence(self.seed).spawn(2)
        self._noise = np.random.default_rng(noise_seq)
        self.rng = np.random.default_rng(self.seed)      # tilt_noise_mv's own stream
        self._noise_x()                                  # the simulated rig's power-on echo
        self._draw_period()
        self._last_rise = 0
        self._triggers = None
        self.disturb.reset()
        self.dialogue = HostDialogue(clear_on_ready=False)

    def _host_opened(self):
        """A host opened the pty, which reset the AVR (the Uno's DTR reset): serve it a fresh
        rig, plant, noise and disturbances included, so every session starts alike."""
        self.plant.reset(self.x0)
        self._restart_sensors()
        self._u = 0.0
        self._last_rx, self._armed = self.harness.cycle, False

    def _noise_x(self):
        return self._noise.normal(0.0, self.noise_x_m) if self.noise_x_m else 0.0

    def _draw_period(self):
        """The next control period's sensor noise, in the simulated rig's order: θ, then x."""
        nth = self._noise.normal(0.0, self.noise_theta_rad) if self.noise_theta_rad else 0.0
        self._nth, self._nx = nth, self._noise_x()

    def _board_s(self, cycle=None):
        return (self.harness.cycle if cycle is None else cycle) / self.harness.freq_hz

    def _sensors(self):
        s = self.plant.state
        now = self._board_s()
        if self.tilt_override_mv is not None:
            mv = float(self.tilt_override_mv)
        else:
            mv = 1000.0 * float(self.tilt.volts(s[2] + self._nth))
            mv += self.disturb.tilt_offset_mv(now)
            if self.tilt_noise_mv:
                mv += self.tilt_noise_mv * float(self.rng.standard_normal())
        mv = min(5000.0, max(0.0, mv))
        if self.echo_override is not None:
            echo = int(self.echo_override)
        elif self.plant.off_beam:
            echo = 0
        else:
            lost, extra = self.disturb.ping(now)
            # the time itself: the sketch's timer rounds it, as the chip does
            echo = 0.0 if lost else float(self.ping.echo_time_us(s[0] + self._nx + extra))
        return s, mv, echo

    def _step_us(self, n_us):
        """``n_us``, or shorter so that the step ends just before the next control step."""
        if not (self.align and self._last_rise):
            return n_us
        f = self.harness.freq_hz // 1_000_000
        now = self.harness.cycle
        due = self._last_rise + self._period_cycles
        while due <= now:                     # a step skipped (a long command, a reset)
            due += self._period_cycles
        lo, hi = due - (_ALIGN_US + _ALIGN_SLACK_US) * f, due - 20 * f
        end = now + n_us * f
        if lo <= end <= hi or end < lo:
            return n_us
        m = ((due - _ALIGN_US * f - now) // f) // 10 * 10
        return int(m) if m >= 10 else n_us

    def step(self, n_us=STEP_US):
        """One lockstep step of at most ``n_us`` µs: sensors → AVR → motor → plant.

        Returns
        -------
        HarnessStep
        """
        with self._lock:
            n_us = self._step_us(n_us)
            t0 = self._board_s()
            s, mv, echo = self._sensors()
            r = self.harness.step(mv, echo, n_us)
            # a line that starts in this step comes from the control step that began last
            # before it; one that began in this step cannot have sent anything yet (the
            # step starts just before it, and a frame waits for the step's echo)
            tx_step = self._last_rise if (r.rise and r.rise != self._last_rise) else r.rise
            if r.hosts and not self._hosts:      # a host opened the pty: the AVR was reset
                self._host_opened()
            elif r.resets != self._resets:       # a reset: its banner comes
                self.dialogue = HostDialogue(clear_on_ready=False)
            self._hosts, self._resets = r.hosts, r.resets
            if r.rise:
                self._last_rise = r.rise
            if self._triggers is not None and r.triggers != self._triggers:
                self._draw_period()              # this period's trigger latched: the next one
            self._triggers = r.triggers
            if r.rx:
                self._note("rx", r.rx)
                self.disturb.host(r.rx)
                self.dialogue.host(r.rx)
                self._last_rx = r.cycle
            if r.tx:
                self._take_tx(r.tx, r.cycle, tx_step or r.cycle)
                self.dialogue.board(r.tx)
            u = r.volts(self.supply_v)
            dz = self.disturb.deadband_V
            if dz:
                u = float(_blocks.deadzone(u, dz))
            self._u = u
            dv = self.disturb.kick(t0)
            if dv:
                self.plant.kick(dv)
            push = self.disturb.push(t0)
            if push:
                self.plant.step(u, n_us * 1e-6, push=push)
            else:                                # any plant with step(u, dt) will do
                self.plant.step(u, n_us * 1e-6)
            if self.record:
                self._hist.append((r.cycle, *s, mv, echo, r.duty, r.reverse, u, r.triggers))
            return r

    def _take_tx(self, data, cycle, step=None):
        if not self._rxbuf:
            self._line_step = step
        self._rxbuf += data
        while (i := self._rxbuf.find(b"\n")) >= 0:
            line = bytes(self._rxbuf[:i + 1])
            del self._rxbuf[:i + 1]
            line_step, self._line_step = self._line_step, step
            if line.startswith(b"T"):
                try:
                    f = Frame.decode(line)
                except FrameError:
                    self.bad_frames += 1
                    continue
                self.frames.append((cycle, f))
                self._note("frame", f"seq={f.seq} flags={Flag(f.flags)!s}")
                self.frame_steps.append(line_step or cycle)
                self._armed = bool(f.flags & int(Flag.ARMED))
                self.disturb.frame(f.flags, self._board_s(line_step or cycle))
            else:
                self.lines.append((cycle, line.rstrip(b"\r\n")))

    def _note(self, event, detail=""):
        self.trace.append((time.monotonic(), self._board_s(), event, detail))

    def advance(self, seconds):
        """Run the loop for ``seconds`` of simulated time, as fast as possible (no pacing).

        Raises
        ------
        RuntimeError
            The loop is being served (:meth:`start`).
        """
        if self._thread is not None:
            raise RuntimeError("the rig is being served (start()); stop() it before advance()")
        f = self.harness.freq_hz // 1_000_000
        end = self.harness.cycle + max(0, round(seconds * 1e6)) * f
        while (left := (end - self.harness.cycle) // f) > 0:
            self.step(min(STEP_US, left))

    def command(self, line, timeout_s=0.5):
        """Send one command line on the simulated wire and run until its reply (scripted use).

        Parameters
        ----------
        line : str
            A protocol command, without its newline.
        timeout_s : float
            Simulated time to wait for the reply (s).

        Returns
        -------
        str
            The reply line.

        Raises
        ------
        HarnessError
            No reply within ``timeout_s``.
        """
        n = len(self.lines)
        self.harness.write(line.encode("ascii") + b"\n")
        for _ in range(max(1, round(timeout_s * 1e6 / STEP_US))):
            self.step()
            for _, reply in self.lines[n:]:
                if not reply.startswith(b"READY"):
                    return reply.decode("ascii", "replace")
        raise HarnessError(f"no reply to {line!r} within {timeout_s} s of simulated time")

    def wait_ready(self, timeout_s=3.0):
        """Run until the sketch's ``READY`` line (simulated time); return it."""
        for _ in range(max(1, round(timeout_s * 1e6 / STEP_US))):
            for _, line in self.lines:
                if line.startswith(b"READY"):
                    return line.decode("ascii")
            self.step()
        raise HarnessError(f"no READY within {timeout_s} s of simulated time")

    def history(self):
        """The recorded steps as a dict of numpy arrays.

        Returns
        -------
        dict
            ``t`` (s, end of step), ``x`` (m), ``x_dot`` (m/s), ``theta`` (rad),
            ``theta_dot`` (rad/s): the plant's true state at the start of the step;
            ``tilt_mv``, ``echo_us``: the sensor inputs (the echo to the cycle, as the PING
            gives it; it answers the step's trigger, if one comes); ``duty``, ``reverse``: the
            PWM at the end of the step; ``u`` (V): the voltage the plant got over the step (the
            PWM averaged, less a deadband); ``triggers``: PING triggers so far.
        """
        with self._lock:
            h = np.array(self._hist, dtype=float).reshape(-1, 11)
        names = ("t", "x", "x_dot", "theta", "theta_dot", "tilt_mv", "echo_us", "duty", "reverse",
                 "u", "triggers")
        out = {name: h[:, i].copy() for i, name in enumerate(names)}
        out["t"] /= self.harness.freq_hz
        return out

    # -- serving ----------------------------------------------------------------------------------
    def start(self, speedup=None, lockstep=True):
        """Serve: run the loop on a background thread, paced to ``speedup`` × real time.

        Parameters
        ----------
        speedup : float, optional
            Simulated seconds per wall-clock second at most; None = 1 (real time, as the
            hardware, so a host's timing and the firmware watchdog mean what they mean on
            the rig); ``math.inf`` = unpaced, as fast as simavr runs. In either case the board
            never runs more than :data:`HOST_AHEAD_BYTES` of output ahead of its host: a host
            that reads slowly, or pauses, slows or stops board time, so it loses no byte and
            the watchdog does not trip for it.
        lockstep : bool
            While a host has the pty open, run only while the board owes it output (its
            banner, a reply, telemetry) or its bytes wait for the wire, as
            ``Rig.connect("fil")`` does in-process: board time then does not pass while the
            host thinks between commands, so a session gives the same result however slow
            the host (to the few µs at which its heartbeats land). False: board time runs on
            regardless (still never ahead of what the host has read). A host opening the pty
            resets the AVR (the Uno's DTR reset) and, served, the plant, the noise and the
            disturbances too, so every session starts alike.

        Raises
        ------
        ValueError
            A non-positive speedup.
        """
        speedup = 1.0 if speedup is None else float(speedup)
        if not speedup > 0:
            raise ValueError(f"speedup = {speedup!r} is out of range; allowed: > 0")
        if self._thread is not None:
            return
        from ..simulate import kernel

        kernel.enabled()      # numba loads here, not in the loop's first plant step (seconds)
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, args=(speedup, bool(lockstep)),
                                        daemon=True, name="bblab-fil")
        self._thread.start()

    def _serve(self, speedup, lockstep=True):
        t0_sim, t0_wall = self.time_s, time.monotonic()
        try:
            while not self._stop.is_set():
                r = self.step()
                hold = r.unread >= HOST_AHEAD_BYTES or (
                    lockstep and r.hosts and not (self.dialogue.owes or r.pending))
                if hold and self._wait_for_host(lockstep, r):
                    t0_sim, t0_wall = self.time_s, time.monotonic()   # board time stood still
                    continue
                if lockstep and r.hosts and self._armed and not r.pending and self._wdg_due(r):
                    self._wait_for_message()
                    t0_sim, t0_wall = self.time_s, time.monotonic()
                    continue
                if math.isfinite(speedup):
                    ahead = (self.time_s - t0_sim) / speedup - (time.monotonic() - t0_wall)
                    if ahead > 0.002:
                        time.sleep(ahead)
                    elif ahead < -0.05:
                        self._note("late", f"{-ahead:.3f} s behind the pace")
                    self.lag_s = max(self.lag_s, -ahead)
        except Exception as e:   # noqa: BLE001 - reported to the caller by stop()/error
            self.error = e

    def _wdg_due(self, r):
        """Whether the watchdog would trip within the next 15 ms of board time (and this
        silence has not had its wait yet)."""
        f = self.harness.freq_hz
        return (self._waited_rx != self._last_rx
                and (r.cycle - self._last_rx) / f >= self.dialogue.wdg_ms * 1e-3 - 0.015)

    def _wait_for_message(self):
        """Hold board time for a slow host's next message, up to :data:`WATCHDOG_GRACE_S`
        (once per silence: a host that stays silent then trips the watchdog, as on the rig)."""
        t0 = time.monotonic()
        self.host_waits += 1
        self.watchdog_waits += 1
        self._waited_rx = self._last_rx
        self._note("wdg-wait", f"last host byte {self._board_s(self._last_rx):.4f} s")
        why = "stopped"
        while not self._stop.is_set():
            if time.monotonic() - t0 >= WATCHDOG_GRACE_S:
                self.watchdog_expired += 1
                why = "expired"
                break
            with self._lock:
                link = self.harness.link()
            if link["pending"] or not link["hosts"] or link["resets"] != self._resets:
                why = f"link {link}"
                break
            time.sleep(0.0005)
        self.host_wait_s += time.monotonic() - t0
        self._note("wdg-end", f"{why} after {time.monotonic() - t0:.3f} s")

    def _wait_for_host(self, lockstep, r):
        """Board time stands still until the host has read what was sent (down to a frame's
        worth) and, in lockstep, until the board owes it something or it wrote. Returns
        whether it waited."""
        t0 = time.monotonic()
        self.host_waits += 1
        self._note("hold", f"unread={r.unread} pending={r.pending} owes={self.dialogue.owes}")
        while not self._stop.is_set():
            with self._lock:
                link = self.harness.link()
            if (link["hosts"] > 0) != (self._hosts > 0) or link["resets"] != self._resets:
                break                            # a host came or went, or a reset: step on
            # behind, unless it wrote: a host that threw its input away (tcflush) and asks
            # for a reply gets it
            behind = link["unread"] >= HOST_AHEAD_BYTES // 4 and not link["pending"]
            idle = lockstep and link["hosts"] and not (self.dialogue.owes or link["pending"])
            if not (behind or idle):
                break
            time.sleep(0.0005)
        self.host_wait_s += time.monotonic() - t0
        self._note("held", f"{time.monotonic() - t0:.4f} s")
        return True

    def stop(self):
        """Stop serving (the harness keeps its state); re-raise an error of the loop."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
        if self.error is not None:
            e, self.error = self.error, None
            raise HarnessError(f"the firmware loop failed: {e}") from e

    def close(self):
        """Stop serving and end the harness."""
        try:
            self.stop()
        finally:
            self.harness.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
