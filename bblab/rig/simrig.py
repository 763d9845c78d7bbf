# rig/simrig.py - the simulated rig: the firmware port against the simulated plant and sensors
"""A simulated rig that speaks the real protocol bytes.

:class:`SimRig` is the rig without any I/O: the firmware core port
(:class:`bblab.rig.firmware.Core`) driving :class:`bblab.simulate.Plant` through the
sensors of :mod:`bblab.simulate.sensors` (SCA100T tilt sensor on a 10-bit ADC, PING echo in µs,
one period late as on the Uno), with seeded sensor noise and fault injection
(:class:`Faults`). The firmware advances 10 ms per control period together with the plant.

Its transports live in :mod:`bblab.rig.simlink` and take a :class:`SimRig`:
:class:`~bblab.rig.simlink.SimSerial` (in-process, lockstep by default;
``Rig.connect("sim")`` uses it) and :class:`~bblab.rig.simlink.SimServer`
(``socket://127.0.0.1:PORT`` in real time × ``speedup``, or a pty in lockstep with its host),
which ``bblab rig serve`` runs. The dependency is one-way: this module knows nothing of its transports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import simulate as _simulate
from ..simulate import blocks as _blocks
from ..simulate import sensors as _sensors
from .disturbing import RigDisturbance
from .firmware import Core
from .link import PERIOD_S, PERIOD_US
from .replies import tag_simulated

__all__ = ["FIRMWARE_ACTUATION_US", "NOISE_THETA_RAD", "NOISE_X_M", "Faults", "SimRig",
           "rig_plant"]

NOISE_X_M = 0.2e-3
"""Default PING position noise, standard deviation (m)."""
NOISE_THETA_RAD = 0.5e-3
"""Default tilt-sensor angle noise, standard deviation (rad), before the ADC."""
FIRMWARE_ACTUATION_US = 830
"""When the reference sketch's new PWM reaches the motor pins, after its control step starts
(µs): 831 µs mean, 11 µs standard deviation, measured in firmware in the loop (the harness
averages the PWM over each step, so the cycle of the write shows)."""
_OUTBOX_CAP = 1 << 18      # bytes kept for a host that does not read (a UART would drop them)


@dataclass(frozen=True)
class Faults:
    """Faults the simulated link injects.

    Parameters
    ----------
    drop : float
        Probability that a telemetry frame is lost on the way (0 … 1).
    corrupt : float
        Probability that one byte of a frame (between ``T`` and ``\\n``) is changed.
    disconnect_s : float or None
        Board time after power-on at which the rig disconnects (s), or never.
    disconnect_after : int or None
        The link drops right after the rig has put this many telemetry frames on it
        (frames the ``drop`` fault loses do not count; corrupted ones do), or never. The
        host receives exactly these frames, then the link breaks: unlike
        ``disconnect_s``, this does not depend on when the host connects or how fast it is.

    Examples
    --------
    >>> Faults.parse("drop=0.1,corrupt=0.05,disconnect_after=40")
    Faults(drop=0.1, corrupt=0.05, disconnect_s=None, disconnect_after=40)
    """

    drop: float = 0.0
    corrupt: float = 0.0
    disconnect_s: float | None = None
    disconnect_after: int | None = None

    def __post_init__(self):
        for name in ("drop", "corrupt"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"faults.{name} = {v!r} is out of range; allowed: 0 … 1 (probability)")
        if self.disconnect_s is not None and not (self.disconnect_s > 0 and math.isfinite(self.disconnect_s)):
            raise ValueError(f"faults.disconnect = {self.disconnect_s!r} is out of range; "
                             "allowed: finite and > 0 (s)")
        n = self.disconnect_after
        if n is not None and not (isinstance(n, (int, np.integer)) and not isinstance(n, bool)
                                  and n >= 1):
            raise ValueError(f"faults.disconnect_after = {n!r} is out of range; allowed: an "
                             "integer >= 1 (frames)")

    @classmethod
    def parse(cls, text):
        """Parse ``"drop=P,corrupt=P,disconnect=T,disconnect_after=N"`` (any subset, any
        order; '' = none).

        Raises
        ------
        ValueError
            An unknown key or a value that is not a number.
        """
        kw = {}
        names = {"drop": "drop", "corrupt": "corrupt", "disconnect": "disconnect_s",
                 "disconnect_after": "disconnect_after"}
        for item in filter(None, (s.strip() for s in (text or "").split(","))):
            key, sep, val = item.partition("=")
            if not sep or key not in names:
                raise ValueError(f"fault {item!r} is not allowed; allowed: drop=P, corrupt=P, "
                                 "disconnect=T (board s), disconnect_after=N (frames)")
            try:
                kw[names[key]] = float(val)
            except ValueError:
                raise ValueError(f"fault {key} = {val!r} is not a number") from None
            if key == "disconnect_after":
                n = kw[names[key]]
                kw[names[key]] = int(n) if n.is_integer() else n
        return cls(**kw)

    def to_dict(self):
        """The faults as a plain dict (``disconnect_after`` only when set, so the metadata of
        runs without it reads as before it existed)."""
        out = {"drop": self.drop, "corrupt": self.corrupt, "disconnect_s": self.disconnect_s}
        if self.disconnect_after is not None:
            out["disconnect_after"] = self.disconnect_after
        return out


def rig_plant(params=None, variant="published", plant_options=None):
    """The plant every simulated rig runs: :class:`bblab.simulate.Plant`, nonlinear.

    The simulated rig and firmware in the loop both build their plant here, so that the same
    options give the same plant. The published variant leaves the x·θ̇² term out unless
    asked (its θ is the motor-shaft angle, so the term would be 187.68² too large; as
    :mod:`bblab.simulate.fit` does). Firmware in the loop used to keep it: that made its
    5 cm step overshoot 18–22 % where the simulated rig's overshot 3 %.

    Parameters
    ----------
    params, variant
        Plant parameters and model variant.
    plant_options : dict, optional
        Keyword arguments of :class:`bblab.simulate.Plant` (``nonlinear``, ``friction``,
        ``backlash``, ``load``, ``substep_s``, ``centripetal``).

    Returns
    -------
    (bblab.simulate.Plant, dict)
        The plant and the options it was made with (``centripetal`` filled in).

    Examples
    --------
    >>> plant, opts = rig_plant()
    >>> opts, plant.coefficients["c"]
    ({'centripetal': False}, 0.0)
    """
    opts = dict(plant_options or {})
    if variant == "published":
        opts.setdefault("centripetal", False)
    return _simulate.Plant(params, variant, **opts), opts


class SimRig:
    """The firmware port, the plant and the sensors, advanced one control period at a time.

    Parameters
    ----------
    params : Params or str, optional
        Plant parameters (default the report's).
    variant : {"published", "corrected"}
        Plant model variant.
    x0 : array_like, shape (4,), optional
        State at power-on (default at rest at the centre).
    seed : int
        Seed of the sensor noise and of the injected faults.
    noise_x_m, noise_theta_rad : float
        Sensor noise standard deviations (m, rad).
    faults : Faults or str, optional
    plant_options : dict, optional
        Keyword arguments of :class:`bblab.simulate.Plant` (``nonlinear``, ``friction``,
        ``backlash``, ``load``, ``substep_s``, ``centripetal``). The published variant
        leaves the x·θ̇² term out unless asked (its θ is the motor-shaft angle, so the term
        would be 187.68² too large; as :mod:`bblab.simulate.fit` does).
    deadzone_V : float
        Motor deadzone (V): the shaft does not turn below it (:func:`bblab.simulate.blocks.deadzone`).
    supply_V : float
        Motor supply (V): the motor sees ±duty/255 of it, the PWM the firmware drives.
    tilt, ping : bblab.simulate.sensors.TiltSensor, bblab.simulate.sensors.Ping, optional
        The sensors (default: the report's, 2.4 V level, PING 0.5 m from the centre).
    actuation_us : int
        How long after the period starts the motor gets the new PWM (µs): the firmware's
        computation. 0 (the default) applies it at once; the reference sketch takes about
        830 µs (:data:`FIRMWARE_ACTUATION_US`, measured in firmware in the loop), which is
        what makes the two agree to the quantization (:mod:`bblab.rig.fidelity`).
    disturb : bblab.simulate.disturb.Disturbances or str or dict, optional
        Disturbances and faults (``"kick:t=2,dv=0.05;deadband:V=0.8"``,
        :mod:`bblab.simulate.disturb`), on the run clock of :mod:`bblab.rig.disturbing`
        (t = 0 at the first ``ARMED`` frame after ``START``); the same spec does the same in
        ``simulate()`` and in firmware in the loop. Logged in :meth:`config`.

    Examples
    --------
    >>> rig = SimRig(seed=1)
    >>> rig.power_on() == rig.take() == b"READY proto=1 fw=1.1.0 minor=2 sim=port\\n"
    True
    >>> rig.receive(b"TEL 1\\n"); rig.advance(); rig.take()[:4]
    b'OK\\nT'
    """

    sim_kind = "port"
    """What it says in the v1.1 ``sim=`` field of its ``READY``/``VER`` lines (PROTOCOL.md): the
    firmware port (:class:`~bblab.rig.firmware.Core`) prints the real firmware's lines, and
    the simulated rig adds the field around it. (None makes it pass for a real rig, which
    only tests of a host's labelling should want.)"""

    def __init__(self, params=None, variant="published", *, x0=None, seed=0, noise_x_m=NOISE_X_M,
                 noise_theta_rad=NOISE_THETA_RAD, faults=None, plant_options=None, tilt=None,
                 ping=None, deadzone_V=0.0, supply_V=12.0, actuation_us=0, disturb=None):
        for name, v in (("noise_x_m", noise_x_m), ("noise_theta_rad", noise_theta_rad)):
            if not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"{name} = {v!r} is out of range; allowed: finite and >= 0")
        self.faults = Faults.parse(faults) if isinstance(faults, str) else (faults or Faults())
        self.seed = int(seed)
        self.noise_x_m, self.noise_theta_rad = float(noise_x_m), float(noise_theta_rad)
        self.x0 = np.zeros(4) if x0 is None else np.asarray(x0, dtype=float).reshape(4)
        self.plant, self.plant_options = rig_plant(params, variant, plant_options)
        self.disturb = RigDisturbance(disturb)
        if not (deadzone_V >= 0 and math.isfinite(deadzone_V)):
            raise ValueError(f"deadzone_V = {deadzone_V!r} is out of range; allowed: finite and >= 0 (V)")
        if not (supply_V > 0 and math.isfinite(supply_V)):
            raise ValueError(f"supply_V = {supply_V!r} is out of range; allowed: finite and > 0 (V)")
        self.deadzone_V, self.supply_V = float(deadzone_V), float(supply_V)
        if not (isinstance(actuation_us, (int, np.integer)) and 0 <= actuation_us < PERIOD_US):
            raise ValueError(f"actuation_us = {actuation_us!r} is out of range; allowed: an "
                             f"integer 0 … {PERIOD_US - 1} (µs)")
        self.actuation_us = int(actuation_us)
        self._u = 0.0
        self.params, self.variant = params, variant
        self.tilt = tilt or _sensors.TiltSensor()
        self.ping = ping or _sensors.Ping()
        self.core = Core()
        self.outbox = bytearray()
        self.powered = False
        self.disconnected = False
        self.now_us = 0
        self.steps = 0
        self.dropped = self.corrupted = 0
        self.frames_out = 0

    def config(self):
        """The settings of this simulated rig as a JSON-ready dict (``disturb`` only with a
        spec, so the metadata of runs without one reads as before)."""
        out = {"seed": self.seed, "variant": self.variant, "x0": self.x0.tolist(),
               "noise_x_m": self.noise_x_m, "noise_theta_rad": self.noise_theta_rad,
               "deadzone_V": self.deadzone_V, "supply_V": self.supply_V,
               "faults": self.faults.to_dict(),
               **({"actuation_us": self.actuation_us} if self.actuation_us else {}),
               "plant_options": {k: str(v) for k, v in self.plant_options.items()},
               "params": getattr(self.params, "name", self.params) or "published"}
        if self.disturb.spec:
            out["disturb"] = self.disturb.config()
        return out

    # -- power and bytes ---------------------------------------------------------------------
    def power_on(self):
        """Reset everything (plant at ``x0``, firmware defaults, seeded RNGs); return ``READY``
        (with ``sim=port``)."""
        noise_seq, fault_seq = np.random.SeedSequence(self.seed).spawn(2)
        self._noise = np.random.default_rng(noise_seq)
        self._fault = np.random.default_rng(fault_seq)
        self.plant.reset(self.x0)
        self.outbox.clear()
        self.now_us = 0
        self.steps = 0
        self.dropped = self.corrupted = 0
        self.frames_out = 0
        self.disconnected = False
        self.powered = True
        self._u = 0.0
        self.disturb.reset()
        ready = tag_simulated(self.core.reset(), self.sim_kind)
        self._echo = self._measure_echo(self.plant.state)   # the PING has been pinging since reset
        self._emit(ready)
        return ready

    def power_off(self):
        """Power off (the port closed): nothing runs until :meth:`power_on`."""
        self.powered = False

    def _emit(self, data):
        if len(self.outbox) + len(data) <= _OUTBOX_CAP:
            self.outbox += data

    def take(self, n=None):
        """Remove and return up to ``n`` bytes (all when None) of the rig's output."""
        n = len(self.outbox) if n is None else min(n, len(self.outbox))
        out = bytes(self.outbox[:n])
        del self.outbox[:n]
        return out

    def receive(self, data):
        """Host → rig bytes, handled between two control steps; replies go to :attr:`outbox`.

        They count as received 1 µs after the start of the last control step (PROTOCOL.md
        *Safety*, the watchdog's reference point): bytes that arrive between two steps come
        after the one and before the other, and the firmware's watchdog then stops the motor
        at the same step.
        """
        if self.powered and not self.disconnected:
            self.disturb.host(data)
            now = (self.now_us - PERIOD_US + 1) & 0xFFFFFFFF if self.steps else self.now_us
            self._emit(tag_simulated(self.core.receive(data, now), self.sim_kind))

    # -- sensors -----------------------------------------------------------------------------
    def _measure_echo(self, state):
        if self.plant.off_beam:
            return 0
        x = float(state[0]) + (self._noise.normal(0.0, self.noise_x_m) if self.noise_x_m else 0.0)
        lost, extra = self.disturb.ping(self.now_us * 1e-6)
        if lost:
            return 0
        echo = int(self.ping.echo_us(x + extra))
        return echo if echo < PERIOD_US else 0     # an echo longer than a period is missed

    def _measure_adc(self, state):
        th = float(state[2]) + (self._noise.normal(0.0, self.noise_theta_rad)
                                if self.noise_theta_rad else 0.0)
        return int(self.tilt.counts(th, offset_V=self.disturb.tilt_offset_mv(self.now_us * 1e-6)
                                    * 1e-3))

    # -- one control period ------------------------------------------------------------------
    @property
    def telemetry_on(self):
        """Whether the firmware is sending telemetry (``TEL`` ≥ 1)."""
        return self.core.s.tel_n > 0

    @property
    def owes_output(self):
        """Whether running on brings output (:mod:`bblab.rig.simlink`'s board interface):
        telemetry is on. Replies and the banner are sent at once."""
        return self.telemetry_on

    @property
    def last_rx_us(self):
        """Board time of the host's last message, as the watchdog counts it (µs)."""
        return self.core.last_rx_us

    @property
    def watchdog_left_us(self):
        """Board time the host has left to send a message before the next control period's
        watchdog check stops the motor (µs; < 0: this period's does), or None while the motor
        is not armed (:mod:`bblab.rig.simserver`'s lockstep waits for a slow host then)."""
        core = self.core
        if not core.armed:
            return None
        return core.s.wdg_ms * 1000 - ((self.now_us - core.last_rx_us) & 0xFFFFFFFF)

    def advance(self, step_us=None):
        """Run one control period: sensors → firmware step → plant for 10 ms.

        Parameters
        ----------
        step_us : int, optional
            Board time the step takes (µs, for ``STAT maxus`` and overruns); default 0: the
            simulated board computes in no time (PROTOCOL.md *Timing*), so its ``maxus`` is 0
            and it counts only late starts as overruns, whatever the host's speed.
        """
        if not self.powered or self.disconnected:
            return
        fd = self.faults
        if fd.disconnect_s is not None and self.now_us >= fd.disconnect_s * 1e6:
            self.disconnected = True
            return
        state = self.plant.state
        adc = self._measure_adc(state)
        echo = self._echo
        core = self.core
        if core.due(self.now_us):
            out = core.step(self.now_us, adc, echo)
            if out.frame is not None:
                self.disturb.frame(out.flags, self.now_us * 1e-6)   # t = 0 of a run?
                core.frame_sent()
                frame = out.frame
                if fd.drop and self._fault.random() < fd.drop:
                    self.dropped += 1
                    frame = None
                elif fd.corrupt and self._fault.random() < fd.corrupt:
                    self.corrupted += 1
                    b = bytearray(frame)
                    i = int(self._fault.integers(1, len(b) - 1))    # not 'T', not '\n'
                    others = [c for c in range(256) if c not in (b[i], 0x0A)]
                    b[i] = others[int(self._fault.integers(len(others)))]
                    frame = bytes(b)
                if frame is not None:
                    self._emit(frame)
                    self.frames_out += 1
                    if fd.disconnect_after is not None and self.frames_out >= fd.disconnect_after:
                        self.disconnected = True    # after this frame: the host gets it
            # the motor sees the PWM: ±duty/255 of the supply, less its deadzone
            u = (-1.0 if out.reverse else 1.0) * out.duty * self.supply_V / 255.0
            dz = self.deadzone_V + self.disturb.deadband_V
            if dz:
                u = float(_blocks.deadzone(u, dz))
            core.step_done(0 if step_us is None else int(step_us))
        else:  # pragma: no cover - the sim calls exactly on schedule
            u = 0.0
        self._echo = self._measure_echo(state)      # this period's echo, used at the next
        now_s = self.now_us * 1e-6
        dv = self.disturb.kick(now_s)               # ẋ only: what the sensors read just now
        if dv:                                      # is the same before or after it
            self.plant.kick(dv)
        push = self.disturb.push(now_s)
        if self.actuation_us:     # the old PWM until the firmware has computed the new one
            self.plant.step(self._u, self.actuation_us * 1e-6, push=push)
            self.plant.step(u, (PERIOD_US - self.actuation_us) * 1e-6, push=push)
        else:
            self.plant.step(u, PERIOD_S, push=push)
        self._u = u
        self.now_us += PERIOD_US
        self.steps += 1
