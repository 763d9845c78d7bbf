# rig/fil_timing.py - firmware in the loop: the control step's cycles per mode, CPU load, speed
"""Timing the compiled firmware in simavr: cycles per control step, CPU load, speed.

* :func:`measure_timing` runs the sketch closed loop against the plant and returns a
  :class:`StepTiming` (cycle-exact, from the sketch's timing probe pin, and the frame's text
  encoding timed on its own); :func:`measure_modes` does it for every controller mode of
  protocol v1.2 (:data:`MODES`, :func:`mode_lines`).
* :func:`arm_closed_loop` configures and starts closed-loop control on a scripted
  :class:`~bblab.rig.fil_rig.FirmwareRig`; :func:`default_gains` are the report's
  second design.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .command_lines import (
    est_line,
    gains_line,
    int_line,
    ki_line,
    lim_line,
    nbar_line,
    observer_lines,
    ref_line,
    tel_line,
)
from .fil_harness import HarnessError
from .fil_rig import FirmwareRig
from .replies import parse_stat

__all__ = [
    "MODES",
    "StepTiming",
    "arm_closed_loop",
    "default_gains",
    "measure_modes",
    "measure_timing",
    "mode_lines",
]

MODES = ("plain", "integral", "observer", "integral+observer")
"""The controller modes of protocol v1.2, as :func:`mode_lines` sets them up."""

_REPORT_SYMBOL = "Core6report"
"""The firmware's ``Core::report`` (the frame's text, after the motor output), timed apart."""


@dataclass(frozen=True)
class StepTiming:
    """How long the firmware's control step takes, measured in simavr.

    The step is timed by the sketch's timing probe pin (high for the whole step, pin D6 in
    the reference pinout), cycle-exact, including the interrupts that hit it.

    Attributes
    ----------
    steps : int
        Control steps measured.
    mean_cycles, max_cycles : float, int
        Cycles per control step (16 per µs) in the measured span (closed loop, settled).
    worst_cycles : int
        The longest step of the whole run, arming and command handling included.
    freq_hz : int
        AVR clock (Hz).
    period_cycles : float
        Mean cycles between PING triggers (160 000 at 100 Hz).
    cpu_load : float
        Fraction of all cycles spent inside control steps (0 … 1).
    trigger_to_frame_cycles : float
        Mean cycles from the PING trigger to the first byte of that step's frame.
    maxus : int
        The firmware's own ``STAT maxus`` (µs, micros() resolution 4 µs).
    overruns : int
        The firmware's ``STAT ovr``.
    realtime_factor : float
        Simulated seconds per wall-clock second of the whole loop (AVR + plant + pipes).
    avr_realtime_factor : float
        The same for simavr alone (10 ms lockstep steps, plant held).
    report_mean_cycles, report_max_cycles : float, int
        The frame's text encoding (``Core::report``, after the step: firmware 1.1.0), per
        call; 0 when the sketch has no such function.

    Examples
    --------
    >>> t = StepTiming(100, 13400.0, 13700, 15000, 16_000_000, 160000.0, 0.084, 13600.0, 940, 0,
    ...                3.0, 5.0, 1600.0, 1650)
    >>> round(t.mean_ms, 3), t.within_goal
    (0.838, True)
    """

    steps: int
    mean_cycles: float
    max_cycles: int
    worst_cycles: int
    freq_hz: int
    period_cycles: float
    cpu_load: float
    trigger_to_frame_cycles: float
    maxus: int
    overruns: int
    realtime_factor: float
    avr_realtime_factor: float
    report_mean_cycles: float = 0.0
    report_max_cycles: int = 0

    GOAL_US = 1000
    """The issue's goal: one control step in at most 1 ms."""

    @property
    def mean_ms(self):
        """Mean control step (ms)."""
        return 1e3 * self.mean_cycles / self.freq_hz

    @property
    def max_ms(self):
        """Longest control step (ms)."""
        return 1e3 * self.max_cycles / self.freq_hz

    @property
    def worst_ms(self):
        """Longest control step of the whole run (ms)."""
        return 1e3 * self.worst_cycles / self.freq_hz

    @property
    def within_goal(self):
        """Whether the longest step of the whole run is at most :attr:`GOAL_US`."""
        return self.worst_cycles <= self.GOAL_US * self.freq_hz / 1e6

    def summary(self):
        """A few lines for a log or a notebook (str)."""
        return (f"control step: {self.mean_cycles:.0f} cycles mean ({self.mean_ms:.3f} ms), "
                f"{self.max_cycles} max ({self.max_ms:.3f} ms) over {self.steps} settled steps; "
                f"worst of the run {self.worst_cycles} ({self.worst_ms:.3f} ms); "
                f"goal <= {self.GOAL_US / 1000:g} ms: {'met' if self.within_goal else 'MISSED'}\n"
                f"CPU load of the 100 Hz loop: {100 * self.cpu_load:.1f} % "
                f"(period {self.period_cycles:.0f} cycles); firmware STAT maxus={self.maxus} "
                f"ovr={self.overruns}\n"
                f"frame text after the step: {self.report_mean_cycles:.0f} cycles mean, "
                f"{self.report_max_cycles} max; trigger to frame: "
                f"{self.trigger_to_frame_cycles:.0f} cycles\n"
                f"simulation speed: {self.realtime_factor:.2f}x real time in the loop, "
                f"{self.avr_realtime_factor:.2f}x for simavr alone")


def _design_lines(K, nbar, ref):
    return [gains_line(K), nbar_line(nbar), ref_line(ref)]


def default_gains():
    """K and Nbar of the report's second design: poles −6±6j, −20, −60 on the published model.

    Returns
    -------
    (numpy.ndarray, float)
        K (V/m, V·s/m, V/rad, V·s/rad) and Nbar (V/m).

    Examples
    --------
    >>> K, nbar = default_gains()
    >>> [round(float(k), 2) for k in K], round(nbar, 2)
    ([13.93, 3.25, 0.64, -0.01], 13.93)
    """
    from .. import design, model  # lazy: design pulls in python-control

    d = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])
    return np.asarray(d.K, dtype=float), float(d.Nbar)


def mode_lines(mode):
    """The command lines that set up one controller mode (protocol v1.2), with gains from
    :mod:`bblab.design` for the report's plant.

    ``"plain"``: none (the v1.0 loop). ``"integral"``: the integral gain of
    :func:`bblab.design.place_integral` with the report's poles and one at −2 rad/s,
    ``LIM I 0.5``, ``INT ON``. ``"observer"``: the discrete current estimator with poles
    e^(−(30…33)·T), ``EST OBS``. ``"integral+observer"``: both.

    Parameters
    ----------
    mode : str
        One of :data:`MODES`.

    Returns
    -------
    list of str

    Examples
    --------
    >>> len(mode_lines("plain")), len(mode_lines("observer")), mode_lines("integral")[-1]
    (0, 29, 'INT ON')
    """
    if mode not in MODES:
        raise ValueError(f"mode = {mode!r} is not allowed; allowed: {list(MODES)}")
    from .. import design, model  # lazy: design pulls in python-control

    lines = []
    if "integral" in mode:
        d = design.place_integral(model.linear(), [-6 + 6j, -6 - 6j, -20, -60, -2])
        lines += [ki_line(d.Ki), lim_line("I", 0.5), int_line(True)]
    if "observer" in mode:
        o = design.discrete_observer(model.linear(), 100, np.exp(-np.arange(30, 34) / 100))
        lines += [*observer_lines(o.sys.A, o.sys.B, o.L), est_line("OBS")]
    return lines


def arm_closed_loop(fr, K=None, nbar=None, *, ref=0.0, tel=1, extra=()):
    """Configure and start closed-loop control on a scripted :class:`FirmwareRig`.

    Parameters
    ----------
    fr : FirmwareRig
    K : sequence of 4 float, optional
        Gains (default :func:`default_gains`).
    nbar : float, optional
        Reference gain (default K[0] with the default gains).
    ref : float
        Reference (m).
    tel : int
        Telemetry every ``tel``-th period.
    extra : sequence of str
        More command lines, sent before ``START`` (e.g. ``"LIM WDG 10000"``).

    Raises
    ------
    HarnessError
        A command was refused (the reply is in the message).

    Examples
    --------
    >>> with FirmwareRig(pty=False) as fr:             # doctest: +SKIP
    ...     arm_closed_loop(fr, ref=0.02, extra=["LIM WDG 10000"])
    ...     fr.advance(2.0)
    """
    if K is None:
        K, dn = default_gains()
        nbar = dn if nbar is None else nbar
    if nbar is None:
        raise ValueError("nbar = None is not allowed with explicit K; allowed: a float (V/m)")
    fr.wait_ready()
    for line in [*_design_lines(K, nbar, ref), *extra, "MODE CL", tel_line(tel), "START"]:
        reply = fr.command(line)
        if reply != "OK":
            raise HarnessError(f"{line!r} was refused: {reply}")


def measure_timing(elf=None, *, K=None, nbar=None, ref=0.02, seconds=2.0, seed=0, mode="plain"):
    """Measure the control step in cycles, the loop's CPU load and the simulation speed.

    Runs the firmware closed-loop against the plant (telemetry every period, the worst
    case), lets it settle 0.5 s, then measures over ``seconds`` of simulated time.

    Parameters
    ----------
    elf : str or Path, optional
        Default the reference sketch.
    K, nbar : optional
        Gains (default :func:`default_gains`).
    ref : float
        Reference (m).
    seconds : float
        Measured span (s of simulated time), > 0.
    seed : int
    mode : str
        Controller mode (:data:`MODES`, set up by :func:`mode_lines`).

    Returns
    -------
    StepTiming

    Raises
    ------
    ValueError
        ``seconds`` not > 0.
    HarnessError
        The sketch has no timing probe pin (no step was timed).

    Examples
    --------
    >>> print(measure_timing().summary())              # doctest: +SKIP
    control step: 13370 cycles mean (0.836 ms), 13717 max (0.857 ms) over 200 steps; ...
    """
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds = {seconds!r} is out of range; allowed: finite and > 0 (s)")
    extra = ("LIM WDG 10000", "LIM TH 1.5", *mode_lines(mode))
    with FirmwareRig(elf, seed=seed, pty=False, record=False, step_symbol=_REPORT_SYMBOL) as fr:
        arm_closed_loop(fr, K, nbar, ref=ref, extra=extra)
        fr.advance(0.5)
        h = fr.harness
        q0 = h.query()
        h.zero()
        t0 = time.perf_counter()
        fr.advance(seconds)
        wall = time.perf_counter() - t0
        q = h.query()
        stat = parse_stat(fr.command("STAT"))
        t0 = time.perf_counter()   # simavr alone: 10 ms lockstep steps, inputs held
        n = max(1, round(seconds * 100))
        for _ in range(n):
            h.step(2400.0, 2903, 10_000)
        avr_wall = time.perf_counter() - t0
    if q["probe_n"] == 0:
        raise HarnessError("no control step was timed: the sketch has no timing probe pin "
                           "(pins.h BBLAB_PIN_PROBE, held high during the step)")
    return StepTiming(
        steps=q["probe_n"], mean_cycles=q["probe_sum"] / q["probe_n"], max_cycles=q["probe_max"],
        worst_cycles=max(q0["probe_max"], q["probe_max"]), freq_hz=q["freq"], period_cycles=q["period_sum"] / max(1, q["period_n"]),
        cpu_load=q["probe_sum"] / q["since_z"],
        trigger_to_frame_cycles=q["trigtx_sum"] / max(1, q["trigtx_n"]),
        maxus=stat["maxus"], overruns=stat["ovr"], realtime_factor=seconds / wall,
        avr_realtime_factor=n * 0.01 / avr_wall,
        report_mean_cycles=q.get("step_sum", 0) / max(1, q.get("step_n", 0)),
        report_max_cycles=int(q.get("step_max", 0)))


def measure_modes(elf=None, *, seconds=1.0, seed=0):
    """:func:`measure_timing` for every controller mode (:data:`MODES`).

    Returns
    -------
    dict of str to StepTiming

    Examples
    --------
    >>> for mode, t in measure_modes().items():             # doctest: +SKIP
    ...     print(mode, t.mean_cycles, t.worst_cycles)
    """
    return {m: measure_timing(elf, seconds=seconds, seed=seed, mode=m) for m in MODES}
