# rig/fil_rig.py - firmware in the loop: the compiled sketch in lockstep with the simulated plant
"""The compiled Uno sketch in simavr, in lockstep with :class:`bblab.simulate.Plant`.

:class:`FirmwareRig` closes the loop one step of at most 1 ms at a time:

    plant state → tilt mV, PING echo µs ─► harness (AVR runs n µs) ─► PWM duty, DIR ─► volts → plant

Either serve it (:meth:`~FirmwareRig.start`, then ``bblab.rig.Rig.connect(fr.port)`` on
the pty, paced to real time), or script it deterministically (:meth:`~FirmwareRig.command`,
:meth:`~FirmwareRig.advance`).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np

from .. import simulate as _simulate
from ..simulate import sensors as _sensors
from .fil_build import build_firmware, firmware_dir, sketch_pins
from .fil_harness import STEP_US, Harness, HarnessError
from .frame import Frame, FrameError

__all__ = [
    "FirmwareRig",
]


class FirmwareRig:
    """The rig's firmware in simavr, in lockstep with :class:`bblab.simulate.Plant`.

    Every :data:`STEP_US` the plant's state becomes the sensor inputs (tilt-sensor mV from
    :class:`bblab.simulate.sensors.TiltSensor`, PING echo µs from :class:`bblab.simulate.sensors.Ping`, none
    once the spool is off the beam), the AVR runs that long, and the motor's PWM duty and
    direction become the plant's voltage, ±duty/255 · ``supply_v``, held for the next step.

    Parameters
    ----------
    elf : str or Path, optional
        The Uno firmware (default ``firmware/build/bblab_rig.elf``, built if missing).
    seed : int
        Seed of the sensor-noise generator (``numpy.random.default_rng``).
    x0 : sequence of 4 float, optional
        Initial plant state [x (m), ẋ (m/s), θ (rad), θ̇ (rad/s)]; default at rest at 0.
    plant : bblab.simulate.Plant, optional
        Default ``Plant(params, variant)``, nonlinear.
    params, variant
        For the default plant.
    tilt : bblab.simulate.sensors.TiltSensor, optional
    ping : bblab.simulate.sensors.Ping, optional
    supply_v : float
        Motor supply (V): full duty applies this voltage (the report's 12 V).
    tilt_noise_mv : float
        Standard deviation of Gaussian noise on the tilt-sensor output (mV), default 0.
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
                 tilt=None, ping=None, supply_v=12.0, tilt_noise_mv=0.0, pins=None, pty=True,
                 record=True, sim_tag="fil", step_symbol=None):
        if not (math.isfinite(supply_v) and supply_v > 0):
            raise ValueError(f"supply_v = {supply_v!r} is out of range; allowed: finite and > 0 (V)")
        if not (math.isfinite(tilt_noise_mv) and tilt_noise_mv >= 0):
            raise ValueError(f"tilt_noise_mv = {tilt_noise_mv!r} is out of range; allowed: finite "
                             "and >= 0 (mV)")
        if elf is None:
            elf = firmware_dir() / "build" / "bblab_rig.elf"
            if not elf.exists():
                elf = build_firmware()
        self.elf = Path(elf)
        self.plant = plant if plant is not None else _simulate.Plant(params, variant, nonlinear=True)
        self.plant.reset(x0)
        self.seed, self.x0 = seed, x0
        self.tilt = tilt if tilt is not None else _sensors.TiltSensor()
        self.ping = ping if ping is not None else _sensors.Ping()
        self.supply_v = float(supply_v)
        self.tilt_noise_mv = float(tilt_noise_mv)
        self.rng = np.random.default_rng(seed)
        self.record = bool(record)
        self.echo_override = None     # int µs: replaces the PING echo (fault injection)
        self.tilt_override_mv = None  # float mV: replaces the tilt output
        self.lines = []               # (cycle, bytes) of every non-frame line the AVR sent
        self.frames = []              # (cycle, Frame) of every valid frame
        self.bad_frames = 0
        self._rxbuf = bytearray()
        self._hist = []
        self._u = 0.0
        self._lock = threading.RLock()
        self._thread = None
        self._stop = threading.Event()
        self.lag_s = 0.0
        self.harness = Harness(self.elf, pins=sketch_pins() if pins is None else pins, pty=pty,
                               tap=True, sim_tag=sim_tag, step_symbol=step_symbol)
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
            self.rng = np.random.default_rng(self.seed)
            self._u = 0.0
            self._rxbuf.clear()
            self.lines.clear()
            self.frames.clear()
            self._hist.clear()
            self.bad_frames = 0

    # -- one step ---------------------------------------------------------------------------------
    def _sensors(self):
        s = self.plant.state
        if self.tilt_override_mv is not None:
            mv = float(self.tilt_override_mv)
        else:
            mv = 1000.0 * float(self.tilt.volts(s[2]))
            if self.tilt_noise_mv:
                mv += self.tilt_noise_mv * float(self.rng.standard_normal())
        mv = min(5000.0, max(0.0, mv))
        if self.echo_override is not None:
            echo = int(self.echo_override)
        else:
            echo = 0 if self.plant.off_beam else int(self.ping.echo_us(s[0]))
        return s, mv, echo

    def step(self, n_us=STEP_US):
        """One lockstep step of ``n_us`` µs: sensors → AVR → motor → plant.

        Returns
        -------
        HarnessStep
        """
        with self._lock:
            s, mv, echo = self._sensors()
            r = self.harness.step(mv, echo, n_us)
            self._u = (-1.0 if r.reverse else 1.0) * r.duty / 255.0 * self.supply_v
            self.plant.step(self._u, n_us * 1e-6)
            if r.tx:
                self._take_tx(r.tx, r.cycle)
            if self.record:
                self._hist.append((r.cycle, *s, mv, echo, r.duty, r.reverse, self._u))
            return r

    def _take_tx(self, data, cycle):
        self._rxbuf += data
        while (i := self._rxbuf.find(b"\n")) >= 0:
            line = bytes(self._rxbuf[:i + 1])
            del self._rxbuf[:i + 1]
            if line.startswith(b"T"):
                try:
                    self.frames.append((cycle, Frame.decode(line)))
                except FrameError:
                    self.bad_frames += 1
            else:
                self.lines.append((cycle, line.rstrip(b"\r\n")))

    def advance(self, seconds):
        """Run the loop for ``seconds`` of simulated time, as fast as possible (no pacing).

        Raises
        ------
        RuntimeError
            The loop is being served (:meth:`start`).
        """
        if self._thread is not None:
            raise RuntimeError("the rig is being served (start()); stop() it before advance()")
        for _ in range(max(0, round(seconds * 1e6 / STEP_US))):
            self.step()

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
            ``tilt_mv``, ``echo_us``: the sensor inputs; ``duty``, ``reverse``, ``u`` (V):
            the motor output at the end of the step.
        """
        with self._lock:
            h = np.array(self._hist, dtype=float).reshape(-1, 10)
        names = ("t", "x", "x_dot", "theta", "theta_dot", "tilt_mv", "echo_us", "duty", "reverse", "u")
        out = {name: h[:, i].copy() for i, name in enumerate(names)}
        out["t"] /= self.harness.freq_hz
        return out

    # -- serving ----------------------------------------------------------------------------------
    def start(self, speedup=None):
        """Serve: run the loop on a background thread, paced to ``speedup`` × real time.

        Parameters
        ----------
        speedup : float, optional
            Simulated seconds per wall-clock second; None = 1 (real time, as the hardware,
            so a host's timing and the firmware watchdog mean what they mean on the rig);
            ``math.inf`` = unpaced, as fast as simavr runs.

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
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, args=(speedup,), daemon=True,
                                        name="bblab-fil")
        self._thread.start()

    def _serve(self, speedup):
        t0_sim, t0_wall = self.time_s, time.monotonic()
        try:
            while not self._stop.is_set():
                self.step()
                if math.isfinite(speedup):
                    ahead = (self.time_s - t0_sim) / speedup - (time.monotonic() - t0_wall)
                    if ahead > 0.002:
                        time.sleep(ahead)
                    self.lag_s = max(self.lag_s, -ahead)
        except Exception as e:   # noqa: BLE001 - reported to the caller by stop()/error
            self.error = e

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
