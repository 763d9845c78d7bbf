# tuning.py - gain tuning: a fast linear step for poles or gains, its spec verdict, the slider widget
"""Gain tuning for the ball and beam (report §III–IV, notebook 07).

The report tuned its gains twice: once on paper (−5 ± 5j, then −6 ± 6j so that the full
fourth-order loop meets 4.33 % overshoot and 0.8 s settling) and once on the rig, where the
design that met the specs in simulation did not work and the angle gain went from 0.64 to 5
(final K = [10.7 3.5 5 −0.1]). This module lets a student do both, interactively or
headlessly:

* :func:`step_for_poles` and :func:`step_for_gains`: the linear closed-loop step (with
  Nbar) on a uniform grid and its metrics, in 1–3 ms with the verdict (median 2.7 ms per
  slider move on a loaded 2-core machine, ``benchmarks/bench_slider.py``), so a slider feels
  live, with the process's default BLAS threading: they run their small matrices on one BLAS
  thread (:func:`bblab.design.placement.single_threaded`); on BLAS's threads, one per core,
  the same call took 42 ms there. The grid values are exact to rounding (:func:`step_on_grid`: matrix
  exponentials of the loop with the step appended to its state).
* **Only true numbers.** The metrics are judged against the loop's true final value (its DC
  gain, not the last sample of the record), on a record long enough for the slowest closed-loop
  pole to die out (10/σ). By default the plotted record follows the design (at least 3 s, and
  1.5 times the settling time); a record that ends before the response settles says so
  ("did not settle within T s") instead of showing a settling time.
* :func:`evaluate_specs`: the pass/fail verdict against :data:`REPORT_SPECS`.
* :func:`tuner`: a thin ipywidgets face that wires sliders to the functions above
  (:mod:`bblab.teach.tuner`); its plot is one figure updated in place, about 20 ms per move
  in the kernel; from slider to redrawn plot in the browser 60–160 ms (``tests/test_browser.py``;
  340–440 ms when a new figure was made at every move).

The specs, the pole template and the verdict object live in :mod:`bblab.teach.stepspecs`; the
Monte-Carlo robustness map and :func:`assess` in :mod:`bblab.teach.robustness`. Both are
re-exported here, so ``bblab.teach.tuning.robustness_map`` and ``bblab.teach.tuning.REPORT_SPECS``
keep working.

The pure functions do the work; :func:`tuner` only wires widgets to them, so tests and the
notebook's headless cells call exactly what the sliders call.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import control
import numpy as np
import scipy.linalg

from .. import design as _design
from .. import model as _model
from ..core.metrics import StepMetrics
from ..design.placement import single_threaded
from .robustness import Assessment, RobustnessMap, assess, robustness_map
from .stepspecs import (
    DESIGN_SPECS,
    FAST_POLES,
    REPORT_SPECS,
    Specs,
    SpecVerdict,
    dominant_poles,
    draw_error_band,
    draw_spec_bands,
)
from .tuner import tuner

__all__ = [
    "DESIGN_SPECS",
    "MAX_CHECK_S",
    "MAX_HORIZON_S",
    "FAST_POLES",
    "REPORT_SPECS",
    "Assessment",
    "RobustnessMap",
    "SpecVerdict",
    "Specs",
    "TuningStep",
    "assess",
    "dominant_poles",
    "draw_error_band",
    "draw_spec_bands",
    "evaluate_specs",
    "judged_step",
    "robustness_map",
    "step_for_gains",
    "step_axes",
    "step_for_poles",
    "step_on_grid",
    "tuner",
]


@functools.lru_cache(maxsize=4)
def _plant(variant="published"):
    return _model.linear(variant=variant)


def _check_plant(sys):
    sys = _plant() if sys is None else sys
    if sys.nstates != 4 or sys.ninputs != 1 or sys.isdtime():
        raise ValueError("sys must be the continuous 4-state, single-input ball-and-beam plant")
    return sys


@dataclass(frozen=True)
class TuningStep:
    """A linear closed-loop step response with Nbar, for tuning.

    Attributes
    ----------
    time : numpy.ndarray
        Time (s).
    position : numpy.ndarray
        Spool position x (m).
    control : numpy.ndarray
        Motor voltage u (V).
    reference : float
        Step size (m).
    K : numpy.ndarray, shape (4,), or None
        Gain (V/m, V s/m, V/rad, V s/rad); None for a loop that is not state feedback
        (:func:`bblab.teach.classical.lead_loop`).
    Nbar : float or None
        Reference gain (V/m).
    poles : numpy.ndarray
        Closed-loop poles eig(A − BK) (1/s).
    metrics : StepMetrics
        Metrics of the response (all NaN when it diverged).
    """

    time: np.ndarray = field(repr=False)
    position: np.ndarray = field(repr=False)
    control: np.ndarray = field(repr=False)
    reference: float
    K: np.ndarray
    Nbar: float
    poles: np.ndarray
    metrics: StepMetrics

    @property
    def stable(self):
        """All closed-loop poles in the open left half plane."""
        return bool(np.all(self.poles.real < 0))

    def traces(self, error=True):
        """What :meth:`plot` draws: x (cm), the error x − r (% of the step; left out when
        ``error`` is False) and u (V), each against :attr:`time`.

        Returns
        -------
        list of numpy.ndarray
        """
        with np.errstate(invalid="ignore", over="ignore"):
            err = [100 * (self.position - self.reference) / self.reference] if error else []
        return [self.position * 100, *err, self.control]

    def plot(self, axes=None, specs=None):
        """Position (cm) with the spec bands, the error zoomed onto the ±2 % band, and the
        control effort (V), against time.

        Parameters
        ----------
        axes : sequence of three (or two) matplotlib Axes, optional
            Where to draw; default a new figure with three stacked axes. With two axes the
            zoomed error panel is left out.
        specs : Specs, optional
            Draw its overshoot ceiling and settling band (default :data:`REPORT_SPECS`).

        Returns
        -------
        numpy.ndarray of matplotlib Axes
        """
        import matplotlib.pyplot as plt

        specs = REPORT_SPECS if specs is None else specs
        if axes is None:
            _, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6.5),
                                   height_ratios=(2, 1.3, 1))
        axes = list(axes)
        lines = step_axes(axes, self.reference, specs, self.time[-1])
        for line, y in zip(lines, self.traces(len(axes) == 3)):
            line.set_data(self.time, y)
        for a in axes:   # the time axis and the voltage follow the data (the others are fixed)
            a.relim()
            a.autoscale_view()
        return np.asarray(axes)


def step_axes(axes, reference, specs, t_end):
    """Draw the fixed part of a tuning step's figure and return its empty lines.

    The position axis (cm) gets the spec bands and a fixed height (2.5 steps); with three axes
    the middle one is the error zoomed onto the ±2 % band; the last is the motor voltage (V).
    :meth:`TuningStep.plot` fills the lines once; the tuner's figure
    (:mod:`bblab.teach.tuner`) replaces their data at every slider move.

    Parameters
    ----------
    axes : sequence of three (or two) matplotlib Axes
    reference : float
        Step size (m).
    specs : Specs
    t_end : float
        End of the spec bands (s); the time axis is left to the caller.

    Returns
    -------
    list of matplotlib.lines.Line2D
        The position line, the error line (three axes only) and the voltage line, empty.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt
    >>> _, axes = plt.subplots(3, 1)
    >>> [len(line.get_xdata()) for line in step_axes(axes, 0.05, REPORT_SPECS, 3.0)]
    [0, 0, 0]
    >>> plt.close("all")
    """
    axes = list(axes)
    ax, axu = axes[0], axes[-1]
    draw_spec_bands(ax, reference * 100, specs, t_end)
    (line_x,) = ax.plot([], [], color="C0", label="x")
    ax.set_ylabel("spool position x (cm)")
    lim = 2.5 * abs(reference) * 100
    ax.set_ylim(-0.2 * lim, lim)
    ax.legend(loc="lower right", fontsize="small")
    lines = [line_x]
    if len(axes) == 3:
        draw_error_band(axes[1], specs, t_end)
        lines += axes[1].plot([], [], color="C0")
    lines += axu.plot([], [], color="C1")
    axu.set_ylabel("motor voltage u (V)")
    axu.set_xlabel("time (s)")
    for a in axes:
        a.grid(True, alpha=0.3)
    return lines


def _time_grid(horizon_s, samples):
    horizon_s, samples = float(horizon_s), int(samples)
    if not (np.isfinite(horizon_s) and horizon_s > 0):
        raise ValueError(f"horizon_s = {horizon_s!r} is out of range; allowed: finite and > 0 (s)")
    if samples < 10:
        raise ValueError(f"samples = {samples!r} is out of range; allowed: >= 10")
    return np.linspace(0.0, horizon_s, samples)


#: Longest record the metrics look at (s): a slower loop "did not settle".
MAX_CHECK_S = 1000.0
#: Longest record a default (design-following) horizon shows (s).
MAX_HORIZON_S = 60.0
_MAX_POINTS = 2_000_000


def _check_horizon(poles):
    """How long a record must be for the slowest pole to die out: 10/σ (at least 3 s)."""
    sigma = -float(np.max(poles.real))
    if not sigma > 0:
        return MAX_CHECK_S
    return float(min(max(3.0, 10.0 / sigma), MAX_CHECK_S))


def judged_step(simulate, poles, final_value, amplitude, *, horizon_s=None, samples=None,
                band=0.02, dt_s=1e-3):
    """A step record and its metrics, judged against the loop's true final value.

    The metrics are measured (``control.step_info``) on a record long enough for the slowest
    pole to die out (10/σ, at most :data:`MAX_CHECK_S`); the returned record is ``horizon_s``
    long, by default the larger of 3 s and 1.5 × the settling time (at most
    :data:`MAX_HORIZON_S`). A settling time is reported only when the response is inside the
    band for good before the returned record ends.

    Parameters
    ----------
    simulate : callable
        ``simulate(t) -> (y, u)``: the step response of size ``amplitude`` on the grid t
        (zero initial state).
    poles : array_like of complex
        The closed-loop poles (1/s); any pole with real part >= 0 makes every metric NaN.
    final_value : float
        The true final value of y (units of y), e.g. amplitude × DC gain.
    amplitude : float
        The step size (the reference the response should reach).
    horizon_s, samples, band, dt_s
        As :func:`step_for_gains`.

    Returns
    -------
    t, y, u : numpy.ndarray
        The record.
    metrics : StepMetrics

    Examples
    --------
    >>> import control
    >>> lag = control.ss(control.tf([1.0], [1.0, 1.0]))
    >>> sim = lambda t: (np.asarray(control.step_response(lag, t).outputs), np.zeros(t.size))
    >>> t, y, u, m = judged_step(sim, [-1.0], 1.0, 1.0)
    >>> float(t[-1]), round(m.settling_time_s, 2), m.settled
    (6.0, 3.91, True)
    """
    poles = np.asarray(poles, dtype=complex).reshape(-1)
    dt_s = float(dt_s)
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s = {dt_s!r} is out of range; allowed: finite and > 0 (s)")
    if horizon_s is not None:
        _time_grid(horizon_s, 10 if samples is None else samples)   # validate early
    dt = float(horizon_s) / (int(samples) - 1) if horizon_s is not None and samples is not None \
        else dt_s
    nan = float("nan")
    m, ts = None, nan
    y_inf = float(final_value)
    if np.all(poles.real < 0) and np.isfinite(y_inf) and y_inf != 0.0:
        t_check = _check_horizon(poles)
        if horizon_s is not None:
            t_check = max(t_check, float(horizon_s))
        n = int(min(round(t_check / dt) + 1, _MAX_POINTS))
        tc = np.linspace(0.0, t_check, n)
        yc, uc = (np.asarray(v, dtype=float).reshape(-1) for v in simulate(tc))
        if np.all(np.isfinite(yc)) and np.all(np.isfinite(uc)):
            try:
                info = control.step_info(yc, tc, yfinal=y_inf, SettlingTimeThreshold=band)
            except IndexError:  # never reaches 90 % of the final value within the record
                info = None
            if info is not None:
                ts = float(info["SettlingTime"])
                m = StepMetrics(
                    overshoot_pct=float(info["Overshoot"]),
                    settling_time_s=ts,
                    rise_time_s=float(info["RiseTime"]),
                    steady_state_error=(y_inf - amplitude) / amplitude,
                    peak_control_V=float(np.max(np.abs(uc))),
                    final_value=y_inf,
                    peak_time_s=float(info["PeakTime"]),
                    settled=bool(np.isfinite(ts)),
                    band=band,
                )
    if horizon_s is None:
        horizon_s = 3.0
        if m is not None and np.isfinite(ts) and 1.5 * ts <= MAX_HORIZON_S:
            horizon_s = max(3.0, float(np.ceil(3.0 * ts) / 2.0))   # 1.5 Ts, up to 0.5 s
    if m is not None and not (np.isfinite(ts) and ts <= horizon_s):
        m = replace(m, settling_time_s=nan, settled=False)
    if samples is None:
        samples = int(round(float(horizon_s) / dt_s)) + 1
    t = _time_grid(horizon_s, samples)
    y, u = (np.asarray(v, dtype=float).reshape(-1) for v in simulate(t))
    if m is None:
        with np.errstate(invalid="ignore"):
            peak_u = float(np.nanmax(np.abs(u))) if np.isfinite(u).any() else nan
        m = StepMetrics(nan, nan, nan, nan, peak_u, nan, nan, False, band)
    return t, y, u, m


def step_on_grid(A, B, C, D, t, amplitude):
    """The step response of a continuous LTI system at the points of a uniform grid.

    The input r is held at ``amplitude`` from t = 0 on, so appending r to the state
    (ż = [[A, B], [0, 0]] z) makes the response the free motion of one linear system, which is
    computed with matrix exponentials: ``expm`` at the grid step for 256 points, then blocks of
    256 points at a time. This is exact at the grid points to rounding (about 1e-13 relative,
    where a transfer-function filter loses digits on a fine grid) and takes about 0.4 ms for
    3000 points with BLAS on one thread (the step functions run it so).

    Parameters
    ----------
    A, B, C, D : array_like
        A single-input continuous system (B and D one column).
    t : array_like, shape (N,)
        Uniform grid starting at 0 (s).
    amplitude : float
        The step size.

    Returns
    -------
    numpy.ndarray, shape (outputs, N)
        y(t_k) with zero initial state (diverges freely for an unstable system).

    Examples
    --------
    >>> y = step_on_grid([[-1.0]], [[1.0]], [[1.0]], [[0.0]], np.linspace(0, 1, 3), 2.0)
    >>> np.round(y, 6).tolist()
    [[0.0, 0.786939, 1.264241]]
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)[:, :1]
    C = np.atleast_2d(np.asarray(C, dtype=float))
    D = np.asarray(D, dtype=float).reshape(C.shape[0], -1)[:, :1]
    t = np.asarray(t, dtype=float)
    n, N = A.shape[0], t.size
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A, B[:, 0]
    z0 = np.zeros(n + 1)
    z0[n] = float(amplitude)
    dt = float(t[1] - t[0])
    blk = min(256, N)
    Z = np.empty((n + 1, N))
    with np.errstate(over="ignore", invalid="ignore"):
        step = scipy.linalg.expm(M * dt)
        Z[:, 0] = z0
        for k in range(1, blk):
            Z[:, k] = step @ Z[:, k - 1]
        jump = scipy.linalg.expm(M * dt * blk)
        for start in range(blk, N, blk):
            stop = min(start + blk, N)
            Z[:, start:stop] = (jump @ Z[:, start - blk:start])[:, : stop - start]
        return C @ Z[:n] + D @ Z[n:]


def _linear_step(sys, K, Nbar, t, amplitude):
    """x and u of the continuous loop u = Nbar·r − K·x for a step r, at the grid points."""
    Acl = sys.A - sys.B @ K[None, :]
    C = np.vstack([sys.C[:1], -K[None, :]])
    D = np.array([[0.0], [Nbar]])
    y = step_on_grid(Acl, sys.B[:, :1] * Nbar, C, D, t, amplitude)
    return y[0], y[1]


def step_for_gains(K, Nbar=None, *, sys=None, amplitude=0.05, horizon_s=None, samples=None,
                   band=0.02, dt_s=1e-3):
    """The linear closed-loop step for a gain K and its metrics.

    Parameters
    ----------
    K : array_like, shape (4,)
        State-feedback gain (V/m, V s/m, V/rad, V s/rad).
    Nbar : float, optional
        Reference gain (V/m); default −1/(C(A−BK)⁻¹B), which is K[0] for this plant.
    sys : control.StateSpace, optional
        Continuous plant (default ``bblab.model.linear()``).
    amplitude : float
        Step size (m), non-zero; the report used 0.05 m.
    horizon_s : float, optional
        Length of the record (s). Default: it follows the design, the larger of 3 s and
        1.5 × the settling time (at most :data:`MAX_HORIZON_S`; 3 s for a loop that does not
        settle).
    samples : int, optional
        Number of grid points (≥ 10); default one per ``dt_s``.
    band : float
        Settling band (fraction).
    dt_s : float
        Grid step (s) when ``samples`` is not given; also the resolution of the metrics.

    Returns
    -------
    TuningStep
        Its metrics are taken against the loop's true final value on a record long enough for
        the slowest pole to die out; ``metrics.settled`` is False (and the settling time NaN)
        when the response is not inside the band for good before the record ends. For an
        unstable loop every metric is NaN.

    Raises
    ------
    ValueError
        A K that is not four finite numbers, a zero step, or a bad grid.

    Examples
    --------
    >>> s = step_for_gains([13.9198, 3.2479, 0.6386, -0.0069])
    >>> round(s.metrics.overshoot_pct, 2), round(s.metrics.settling_time_s, 3), round(s.Nbar, 4)
    (3.75, 0.771, 13.9198)
    >>> slow = step_for_poles(0.5, 0.5)          # a slow design: the record follows it
    >>> float(slow.time[-1]), round(slow.metrics.settling_time_s, 2), slow.metrics.settled
    (13.0, 8.5, True)
    >>> short = step_for_poles(0.5, 0.5, horizon_s=3.0)
    >>> short.metrics.settled, round(short.metrics.steady_state_error, 6)
    (False, 0.0)
    """
    sys = _check_plant(sys)
    K = np.asarray(K, dtype=float).reshape(-1)
    if K.size != sys.nstates or not np.isfinite(K).all():
        raise ValueError(f"K = {K.tolist()} is out of range; allowed: {sys.nstates} finite gains")
    if not (np.isfinite(amplitude) and amplitude != 0):
        raise ValueError(f"amplitude = {amplitude!r} is out of range; allowed: finite and non-zero (m)")
    with single_threaded():   # 4x4 and 5x5 matrices: BLAS threads only wait (issue 12)
        return _step_for_gains(sys, K, Nbar, amplitude, horizon_s, samples, band, dt_s)


def _step_for_gains(sys, K, Nbar, amplitude, horizon_s, samples, band, dt_s):
    poles = np.linalg.eigvals(sys.A - sys.B @ K[None, :])
    if Nbar is None:
        try:
            Nbar = _design.reference_gain(sys, K)
        except ValueError:
            Nbar = float(K[0])
    Nbar = float(Nbar)
    final = float("nan")
    if np.all(poles.real < 0):
        Acl = sys.A - sys.B @ K[None, :]
        final = float(amplitude) * Nbar * float(
            (sys.C[:1] @ np.linalg.solve(-Acl, sys.B[:, :1]))[0, 0])
    t, y, u, m = judged_step(lambda tt: _linear_step(sys, K, Nbar, tt, amplitude), poles, final,
                             amplitude, horizon_s=horizon_s, samples=samples, band=band, dt_s=dt_s)
    order = np.lexsort((poles.imag, -poles.real))
    return TuningStep(t, y, u, float(amplitude), K, Nbar, poles[order], m)


def step_for_poles(sigma, omega, *, fast=FAST_POLES, sys=None, amplitude=0.05, horizon_s=None,
                   samples=None, band=0.02, dt_s=1e-3):
    """Place −σ ± jω (and the fast poles), then run :func:`step_for_gains`.

    Parameters
    ----------
    sigma : float
        Real-part magnitude of the dominant pair (1/s), > 0.
    omega : float
        Damped frequency (rad/s), ≥ 0.
    fast : (float, float)
        The two other poles (1/s), < 0.
    sys, amplitude, horizon_s, samples, band, dt_s
        As :func:`step_for_gains`.

    Returns
    -------
    TuningStep

    Raises
    ------
    ValueError
        As :func:`dominant_poles` and :func:`step_for_gains`.

    Examples
    --------
    >>> s = step_for_poles(6, 6)
    >>> [round(float(k), 4) for k in s.K]
    [13.9274, 3.2497, 0.6386, -0.0069]
    >>> round(s.metrics.overshoot_pct, 2), round(s.metrics.settling_time_s, 3)
    (3.74, 0.77)
    """
    sys = _check_plant(sys)
    with single_threaded():
        fb = _design.place(sys, dominant_poles(sigma, omega, fast))
        return step_for_gains(fb.K, fb.Nbar, sys=sys, amplitude=amplitude, horizon_s=horizon_s,
                              samples=samples, band=band, dt_s=dt_s)


def evaluate_specs(result, specs=None):
    """Judge a step response (or its metrics) against specs.

    Parameters
    ----------
    result : TuningStep or StepMetrics or object with ``.metrics``
        The response.
    specs : Specs, optional
        Default :data:`REPORT_SPECS` (4.33 %, 0.8 s, 2 %).

    Returns
    -------
    SpecVerdict

    Raises
    ------
    TypeError
        If ``result`` carries no :class:`~bblab.core.metrics.StepMetrics`.

    Examples
    --------
    >>> v = evaluate_specs(step_for_poles(5, 5))
    >>> v.meets_overshoot, v.meets_settling, round(v.settling_time_s, 2)
    (True, False, 0.91)
    >>> evaluate_specs(step_for_poles(6, 6)).passed
    True
    """
    specs = REPORT_SPECS if specs is None else specs
    m = result if isinstance(result, StepMetrics) else getattr(result, "metrics", None)
    if not isinstance(m, StepMetrics):
        raise TypeError(f"result must be a TuningStep or StepMetrics, got {type(result).__name__}")
    os_, ts, ess = m.overshoot_pct, m.settling_time_s, m.steady_state_error
    horizon = float("nan")
    if isinstance(result, TuningStep):
        stable = bool(result.stable and np.isfinite(os_) and np.isfinite(ess))
        settled = bool(stable and m.settled and np.isfinite(ts))
        horizon = float(result.time[-1])
    else:
        stable = bool(np.isfinite(os_) and np.isfinite(ts) and np.isfinite(ess))
        settled = stable
    lim = specs.control_limit_V
    peak_u = float(m.peak_control_V)
    return SpecVerdict(
        overshoot_pct=float(os_),
        settling_time_s=float(ts),
        steady_state_error=float(ess),
        peak_control_V=peak_u,
        stable=stable,
        meets_overshoot=bool(stable and os_ < specs.overshoot_pct),
        meets_settling=bool(settled and ts <= specs.settling_time_s),
        meets_steady_state=bool(stable and abs(ess) <= specs.steady_state_error),
        specs=specs,
        settled=settled,
        horizon_s=horizon,
        meets_control=bool(lim is None or (np.isfinite(peak_u) and peak_u <= lim)),
    )
