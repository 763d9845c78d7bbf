# tuning.py - gain tuning: a fast step for poles or gains, the spec verdict, a robustness map, the widget
"""Gain tuning for the ball and beam (report §III–IV, notebook 07).

The report tuned its gains twice: once on paper (−5 ± 5j, then −6 ± 6j so that the full
fourth-order loop meets 4.33 % overshoot and 0.8 s settling) and once on the rig, where the
design that met the specs in simulation did not work and the angle gain went from 0.64 to 5
(final K = [10.7 3.5 5 −0.1]). This module lets a student do both, interactively or
headlessly:

* :func:`step_for_poles` and :func:`step_for_gains`: the linear closed-loop step (with
  Nbar) on a uniform grid and its metrics, in well under a millisecond, so a slider feels
  live. The grid values are exact: the loop is discretized at the grid step with a zero-order
  hold (exact for a step input) and filtered with ``scipy.signal.lfilter``.
* :func:`evaluate_specs`: the pass/fail verdict against :data:`REPORT_SPECS`.
* :func:`robustness_map`: over a grid of two gains, the fraction of Monte-Carlo runs of the
  realistic loop (:mod:`bblab.batch`) that settle, with a progress bar.
* :func:`tuner`: a thin ipywidgets face that wires sliders to the functions above.

The pure functions do the work; :func:`tuner` only wires widgets to them, so tests and the
notebook's headless cells call exactly what the sliders call.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.signal

from . import design as _design
from . import model as _model
from .metrics import StepMetrics, step_metrics

__all__ = [
    "FAST_POLES",
    "REPORT_SPECS",
    "Assessment",
    "RobustnessMap",
    "SpecVerdict",
    "Specs",
    "TuningStep",
    "assess",
    "dominant_poles",
    "draw_spec_bands",
    "evaluate_specs",
    "robustness_map",
    "step_for_gains",
    "step_for_poles",
    "tuner",
]

#: The report's two extra (fast) poles (1/s).
FAST_POLES = (-20.0, -60.0)


@dataclass(frozen=True)
class Specs:
    """Step-response specs.

    Attributes
    ----------
    overshoot_pct : float
        Largest allowed overshoot (%), strictly less than (the report: "less than 4.33 %").
    settling_time_s : float
        Largest allowed settling time (s).
    band : float
        Settling band (fraction of the step).
    steady_state_error : float
        Largest allowed |steady-state error| (fraction of the step).
    """

    overshoot_pct: float = 4.33
    settling_time_s: float = 0.8
    band: float = 0.02
    steady_state_error: float = 0.02

    def __post_init__(self):
        for name, unit in (("overshoot_pct", "%"), ("settling_time_s", "s"),
                           ("steady_state_error", "fraction")):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"specs.{name} = {v!r} is out of range; allowed: finite and > 0 ({unit})")
        if not (0 < self.band < 1):
            raise ValueError(f"specs.band = {self.band!r} is out of range; allowed: 0 < band < 1 (fraction)")


#: The report's specs (§III): < 4.33 % overshoot, 0.8 s 2 % settling, 0 steady-state error
#: (judged as within the 2 % band).
REPORT_SPECS = Specs()


@functools.lru_cache(maxsize=4)
def _plant(variant="published"):
    return _model.linear(variant=variant)


def _check_plant(sys):
    sys = _plant() if sys is None else sys
    if sys.nstates != 4 or sys.ninputs != 1 or sys.isdtime():
        raise ValueError("sys must be the continuous 4-state, single-input ball-and-beam plant")
    return sys


def dominant_poles(sigma, omega, fast=FAST_POLES):
    """The four closed-loop poles −σ ± jω plus the two fast real poles.

    Parameters
    ----------
    sigma : float
        Real-part magnitude of the dominant pair (1/s), > 0.
    omega : float
        Damped frequency (rad/s), ≥ 0 (0 gives a double real pole at −σ).
    fast : (float, float)
        The two other poles (1/s), real and < 0; the report's −20 and −60.

    Returns
    -------
    tuple of complex
        Four poles, the dominant pair first.

    Raises
    ------
    ValueError
        σ ≤ 0, ω < 0, or a fast pole that is not negative.

    Examples
    --------
    >>> dominant_poles(6, 6)
    ((-6+6j), (-6-6j), (-20+0j), (-60+0j))
    """
    sigma, omega = float(sigma), float(omega)
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma = {sigma!r} is out of range; allowed: finite and > 0 (1/s)")
    if not (np.isfinite(omega) and omega >= 0):
        raise ValueError(f"omega = {omega!r} is out of range; allowed: finite and >= 0 (rad/s)")
    fast = tuple(float(f) for f in fast)
    if len(fast) != 2 or not all(np.isfinite(f) and f < 0 for f in fast):
        raise ValueError(f"fast = {fast!r} is out of range; allowed: two finite poles < 0 (1/s)")
    return (complex(-sigma, omega), complex(-sigma, -omega), complex(fast[0]), complex(fast[1]))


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
    K : numpy.ndarray, shape (4,)
        Gain (V/m, V s/m, V/rad, V s/rad).
    Nbar : float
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

    def plot(self, axes=None, specs=None):
        """Position (cm) with the spec bands, and the control effort (V), against time.

        Parameters
        ----------
        axes : sequence of two matplotlib Axes, optional
            Where to draw; default a new figure with two stacked axes.
        specs : Specs, optional
            Draw its overshoot ceiling and settling band (default :data:`REPORT_SPECS`).

        Returns
        -------
        numpy.ndarray of matplotlib Axes
        """
        import matplotlib.pyplot as plt

        specs = REPORT_SPECS if specs is None else specs
        if axes is None:
            _, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5), height_ratios=(2, 1))
        ax, axu = axes
        draw_spec_bands(ax, self.reference * 100, specs, self.time[-1])
        ax.plot(self.time, self.position * 100, color="C0", label="x")
        ax.set_ylabel("spool position x (cm)")
        lim = 2.5 * abs(self.reference) * 100
        ax.set_ylim(-0.2 * lim, lim)
        ax.legend(loc="lower right", fontsize="small")
        axu.plot(self.time, self.control, color="C1")
        axu.set_ylabel("motor voltage u (V)")
        axu.set_xlabel("time (s)")
        for a in axes:
            a.grid(True, alpha=0.3)
        return np.asarray(axes)


def draw_spec_bands(ax, reference, specs, t_end):
    """Shade a step's spec region: the overshoot ceiling and the settling band after Ts.

    Parameters
    ----------
    ax : matplotlib Axes
    reference : float
        Step size, in the axis' units (e.g. cm).
    specs : Specs
    t_end : float
        End of the time axis (s).

    Returns
    -------
    matplotlib Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt
    >>> ax = draw_spec_bands(plt.figure().add_subplot(), 5.0, REPORT_SPECS, 3.0)
    >>> len(ax.lines) >= 2
    True
    """
    r = float(reference)
    ceiling = r * (1 + specs.overshoot_pct / 100)
    ax.axhline(ceiling, color="C3", ls="--", lw=1, label=f"{specs.overshoot_pct:.2f} % OS limit")
    ax.axhline(r, color="0.4", ls=":", lw=1)
    ax.fill_between([specs.settling_time_s, t_end], r * (1 - specs.band), r * (1 + specs.band),
                    color="C2", alpha=0.25, lw=0,
                    label=f"±{100 * specs.band:.0f} % band after {specs.settling_time_s:.2f} s")
    ax.axvline(specs.settling_time_s, color="C2", ls="--", lw=1)
    return ax


def _time_grid(horizon_s, samples):
    horizon_s, samples = float(horizon_s), int(samples)
    if not (np.isfinite(horizon_s) and horizon_s > 0):
        raise ValueError(f"horizon_s = {horizon_s!r} is out of range; allowed: finite and > 0 (s)")
    if samples < 10:
        raise ValueError(f"samples = {samples!r} is out of range; allowed: >= 10")
    return np.linspace(0.0, horizon_s, samples)


def _linear_step(sys, K, Nbar, t, amplitude):
    """x and u of the continuous loop u = Nbar·r − K·x for a step r, at the grid points.

    A step is constant between grid points, so the ZOH discretization at the grid step is
    exact there; the discrete loop is run as two transfer functions with lfilter (C speed).
    """
    n = sys.nstates
    dt = float(t[1] - t[0])
    Acl = sys.A - sys.B @ K[None, :]
    Bcl = sys.B[:, 0] * Nbar
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = Acl * dt
    M[:n, n] = Bcl * dt
    E = scipy.linalg.expm(M)
    Phi, Gam = E[:n, :n], E[:n, n:]
    C = np.vstack([sys.C[:1], -K[None, :]])
    D = np.array([[0.0], [Nbar]])
    num, den = scipy.signal.ss2tf(Phi, Gam, C, D)
    r = np.full(t.size, float(amplitude))
    with np.errstate(over="ignore", invalid="ignore"):
        # zero initial state: y[k] = C x[k] + D r[k] at t_k, x[0] = 0
        y = scipy.signal.lfilter(num[0], den, r)
        u = scipy.signal.lfilter(num[1], den, r)
    return y, u


def step_for_gains(K, Nbar=None, *, sys=None, amplitude=0.05, horizon_s=3.0, samples=3001,
                   band=0.02):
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
    horizon_s : float
        Length of the record (s).
    samples : int
        Number of grid points (≥ 10); 3001 over 3 s is a 1 ms grid.
    band : float
        Settling band (fraction).

    Returns
    -------
    TuningStep

    Raises
    ------
    ValueError
        A K that is not four finite numbers, a zero step, or a bad grid.

    Examples
    --------
    >>> s = step_for_gains([13.9198, 3.2479, 0.6386, -0.0069])
    >>> round(s.metrics.overshoot_pct, 2), round(s.metrics.settling_time_s, 3), round(s.Nbar, 4)
    (3.75, 0.771, 13.9198)
    """
    sys = _check_plant(sys)
    K = np.asarray(K, dtype=float).reshape(-1)
    if K.size != sys.nstates or not np.isfinite(K).all():
        raise ValueError(f"K = {K.tolist()} is out of range; allowed: {sys.nstates} finite gains")
    if not (np.isfinite(amplitude) and amplitude != 0):
        raise ValueError(f"amplitude = {amplitude!r} is out of range; allowed: finite and non-zero (m)")
    t = _time_grid(horizon_s, samples)
    poles = np.linalg.eigvals(sys.A - sys.B @ K[None, :])
    if Nbar is None:
        try:
            Nbar = _design.reference_gain(sys, K)
        except ValueError:
            Nbar = float(K[0])
    Nbar = float(Nbar)
    y, u = _linear_step(sys, K, Nbar, t, amplitude)
    if np.all(np.isfinite(y)) and abs(y[-1]) > 0:
        m = step_metrics(t, y, amplitude, u, band, y0=0.0)
    else:
        nan = float("nan")
        m = StepMetrics(nan, nan, nan, nan, float(np.nanmax(np.abs(u))) if np.isfinite(u).any()
                        else nan, nan, nan, False, band)
    order = np.lexsort((poles.imag, -poles.real))
    return TuningStep(t, y, u, float(amplitude), K, Nbar, poles[order], m)


def step_for_poles(sigma, omega, *, fast=FAST_POLES, sys=None, amplitude=0.05, horizon_s=3.0,
                   samples=3001, band=0.02):
    """Place −σ ± jω (and the fast poles), then run :func:`step_for_gains`.

    Parameters
    ----------
    sigma : float
        Real-part magnitude of the dominant pair (1/s), > 0.
    omega : float
        Damped frequency (rad/s), ≥ 0.
    fast : (float, float)
        The two other poles (1/s), < 0.
    sys, amplitude, horizon_s, samples, band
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
    fb = _design.place(sys, dominant_poles(sigma, omega, fast))
    return step_for_gains(fb.K, fb.Nbar, sys=sys, amplitude=amplitude, horizon_s=horizon_s,
                          samples=samples, band=band)


@dataclass(frozen=True)
class SpecVerdict:
    """Pass/fail of a step response against specs.

    Attributes
    ----------
    overshoot_pct, settling_time_s, steady_state_error, peak_control_V : float
        The measured values (%, s, fraction, V); NaN for a diverged response.
    stable : bool
        Whether the response stayed finite and settled.
    meets_overshoot, meets_settling, meets_steady_state : bool
        Each spec on its own.
    specs : Specs
    """

    overshoot_pct: float
    settling_time_s: float
    steady_state_error: float
    peak_control_V: float
    stable: bool
    meets_overshoot: bool
    meets_settling: bool
    meets_steady_state: bool
    specs: Specs = REPORT_SPECS

    @property
    def passed(self):
        """All specs met."""
        return bool(self.stable and self.meets_overshoot and self.meets_settling
                    and self.meets_steady_state)

    def summary(self):
        """The verdict as fixed-precision text, one line per spec.

        Returns
        -------
        str
        """
        if not self.stable:
            return "unstable or unsettled: the response does not settle ✗"
        mark = {True: "✓", False: "✗"}
        s = self.specs
        ess = 100 * self.steady_state_error
        ess = 0.0 if abs(ess) < 0.005 else ess  # no "-0.00"
        os_ok, ts_ok = mark[self.meets_overshoot], mark[self.meets_settling]
        ess_ok = mark[self.meets_steady_state]
        lines = [
            f"overshoot     {self.overshoot_pct:6.2f} %   (< {s.overshoot_pct:.2f} %)  {os_ok}",
            f"settling time {self.settling_time_s:6.3f} s   (<= {s.settling_time_s:.3f} s) {ts_ok}",
            f"steady state  {ess:+6.2f} %   (|e| <= {100 * s.steady_state_error:.1f} %) {ess_ok}",
            f"peak |u|      {self.peak_control_V:6.3f} V",
            "PASS: meets every spec" if self.passed else "FAIL: misses a spec",
        ]
        return "\n".join(lines)

    def __str__(self):
        return self.summary()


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
        If ``result`` carries no :class:`~bblab.metrics.StepMetrics`.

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
    stable = bool(np.isfinite(m.overshoot_pct) and np.isfinite(m.settling_time_s)
                  and np.isfinite(m.steady_state_error))
    if isinstance(result, TuningStep):
        stable = stable and result.stable
    os_, ts, ess = m.overshoot_pct, m.settling_time_s, m.steady_state_error
    return SpecVerdict(
        overshoot_pct=float(os_),
        settling_time_s=float(ts),
        steady_state_error=float(ess),
        peak_control_V=float(m.peak_control_V),
        stable=stable,
        meets_overshoot=bool(stable and os_ < specs.overshoot_pct),
        meets_settling=bool(stable and ts <= specs.settling_time_s),
        meets_steady_state=bool(stable and abs(ess) <= specs.steady_state_error),
        specs=specs,
    )


# --- robustness map --------------------------------------------------------------------------


@dataclass(frozen=True)
class RobustnessMap:
    """Monte-Carlo outcomes over a grid of two gains (the position gain K[0] and the angle
    gain K[2], the two the report re-tuned on the rig).

    Attributes
    ----------
    k_position : numpy.ndarray, shape (nx,)
        K[0] values (V/m); Nbar follows K[0].
    k_angle : numpy.ndarray, shape (ny,)
        K[2] values (V/rad).
    base_K : numpy.ndarray, shape (4,)
        The gain whose K[1] and K[3] are kept.
    stable_fraction : numpy.ndarray, shape (ny, nx)
        Fraction of runs that stay on the beam and end within 25 % of the step around the
        reference (1).
    pass_fraction : numpy.ndarray, shape (ny, nx)
        Fraction of runs that meet every spec (:func:`evaluate_specs` rules) (1).
    median_overshoot_pct, median_settling_s : numpy.ndarray, shape (ny, nx)
        Medians over the runs that stayed on the beam (%, s); NaN if none did.
    runs : int
        Monte-Carlo runs per cell.
    meta : dict
        Spread, seed, rate, duration, blocks.
    """

    k_position: np.ndarray
    k_angle: np.ndarray
    base_K: np.ndarray
    stable_fraction: np.ndarray
    pass_fraction: np.ndarray
    median_overshoot_pct: np.ndarray
    median_settling_s: np.ndarray
    runs: int
    meta: dict = field(default_factory=dict, repr=False)

    def best(self):
        """The cell with the highest pass fraction (ties: highest stable fraction, then the
        shortest median settling time).

        Returns
        -------
        dict
            ``k_position, k_angle, pass_fraction, stable_fraction, median_settling_s``.
        """
        ts = np.where(np.isfinite(self.median_settling_s), self.median_settling_s, np.inf)
        order = np.lexsort((ts.ravel(), -self.stable_fraction.ravel(), -self.pass_fraction.ravel()))
        iy, ix = np.unravel_index(order[0], self.pass_fraction.shape)
        return {"k_position": float(self.k_position[ix]), "k_angle": float(self.k_angle[iy]),
                "pass_fraction": float(self.pass_fraction[iy, ix]),
                "stable_fraction": float(self.stable_fraction[iy, ix]),
                "median_settling_s": float(self.median_settling_s[iy, ix])}

    def plot(self, ax=None, what="stable_fraction", mark=None):
        """A heat map of one outcome over the gain grid.

        Parameters
        ----------
        ax : matplotlib Axes, optional
        what : {"stable_fraction", "pass_fraction", "median_overshoot_pct", "median_settling_s"}
        mark : dict of str -> (float, float), optional
            Labelled points (K[0], K[2]) to mark, e.g. the report's designs.

        Returns
        -------
        matplotlib Axes
        """
        import matplotlib.pyplot as plt

        labels = {"stable_fraction": "fraction of runs stable (1)",
                  "pass_fraction": "fraction of runs meeting the specs (1)",
                  "median_overshoot_pct": "median overshoot (%)",
                  "median_settling_s": "median 2 % settling time (s)"}
        if what not in labels:
            raise ValueError(f"what = {what!r} is not allowed; allowed: {sorted(labels)}")
        if ax is None:
            _, ax = plt.subplots(figsize=(6, 4.5))
        z = getattr(self, what)
        kw = {"vmin": 0.0, "vmax": 1.0} if what.endswith("fraction") else {}
        im = ax.pcolormesh(self.k_position, self.k_angle, z, shading="nearest", cmap="viridis", **kw)
        ax.figure.colorbar(im, ax=ax, label=labels[what])
        for name, (kx, ka) in (mark or {}).items():
            ax.plot(kx, ka, "o", mfc="none", mec="w", mew=2, ms=10)
            ax.annotate(name, (kx, ka), xytext=(6, 6), textcoords="offset points", color="w")
        ax.set_xlabel("position gain K[0] (V/m)")
        ax.set_ylabel("angle gain K[2] (V/rad)")
        return ax


class _Progress:
    """A progress bar: an ipywidgets.IntProgress in a kernel, a line of text elsewhere."""

    def __init__(self, total, kind, label):
        self.total, self.kind, self.label, self.done = int(total), kind, label, 0
        self.bar = None
        if kind == "auto":
            kind = "widget" if _in_kernel() else "text"
            self.kind = kind
        if kind == "widget":
            import ipywidgets as widgets
            from IPython.display import display

            self.bar = widgets.IntProgress(value=0, min=0, max=self.total, description=label)
            display(self.bar)
        elif kind not in ("text", None):
            raise ValueError(f"progress = {kind!r} is not allowed; allowed: ['auto', 'widget', 'text', None]")

    def advance(self):
        self.done += 1
        if self.bar is not None:
            self.bar.value = self.done
        elif self.kind == "text":
            end = "\n" if self.done == self.total else ""
            print(f"\r{self.label}: {self.done}/{self.total}", end=end, flush=True)


def _in_kernel():
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover
        return False
    ip = get_ipython()
    return ip is not None and getattr(ip, "kernel", None) is not None


def robustness_map(k_position, k_angle, *, base_K=None, runs=12, spread=0.1, seed=0, blocks=None,
                   rate_hz=100.0, duration_s=4.0, amplitude=0.05, specs=None, params=None,
                   variant="published", progress="auto"):
    """Monte-Carlo robustness of the realistic loop over a grid of K[0] and K[2].

    Every cell runs the same ``runs`` uncertain plants (common random numbers, drawn by
    :func:`bblab.batch.sample_coefficients`: a, p and b each within ±``spread``), so the
    map's contrast comes from the gains, not from the draw. Each row of the grid is one
    vectorised :func:`bblab.batch.monte_carlo` call; the progress bar advances per row.

    Parameters
    ----------
    k_position : array_like, shape (nx,)
        Position gains K[0] (V/m), > 0; Nbar = K[0].
    k_angle : array_like, shape (ny,)
        Angle gains K[2] (V/rad).
    base_K : array_like, shape (4,), optional
        Source of K[1] and K[3] (default: the report's −6 ± 6j design).
    runs : int
        Monte-Carlo runs per cell, ≥ 1.
    spread : float
        Relative parameter spread, 0 ≤ spread < 1.
    seed : int
        Seed of the parameter draw and the sensor noise.
    blocks : bblab.blocks.Blocks, optional
        The loop's blocks (default: ideal, i.e. only the parameter spread and sampling).
    rate_hz, duration_s : float
        Loop rate (Hz) and run length (s).
    amplitude : float
        Step size (m).
    specs : Specs, optional
        For ``pass_fraction`` (default :data:`REPORT_SPECS`).
    params, variant
        The nominal plant.
    progress : {"auto", "widget", "text", None}
        "auto": an ``ipywidgets.IntProgress`` inside a Jupyter kernel, else a text line.

    Returns
    -------
    RobustnessMap

    Raises
    ------
    ValueError
        An empty grid, a non-positive K[0], or bad Monte-Carlo settings.

    Examples
    --------
    >>> m = robustness_map([8.0, 14.0], [0.3, 0.64], runs=4, duration_s=3.0, progress=None)
    >>> m.stable_fraction.shape, float(m.stable_fraction[1, 1])
    ((2, 2), 1.0)
    """
    from .batch import monte_carlo, sample_coefficients

    kx = np.asarray(k_position, dtype=float).reshape(-1)
    ka = np.asarray(k_angle, dtype=float).reshape(-1)
    if kx.size == 0 or ka.size == 0:
        raise ValueError("k_position and k_angle must each have at least one value")
    if not (np.all(np.isfinite(kx)) and np.all(kx > 0)):
        raise ValueError(f"k_position = {kx.tolist()} is out of range; allowed: finite and > 0 (V/m)")
    if not np.all(np.isfinite(ka)):
        raise ValueError(f"k_angle = {ka.tolist()} is out of range; allowed: finite (V/rad)")
    if not (isinstance(runs, (int, np.integer)) and runs >= 1):
        raise ValueError(f"runs = {runs!r} is out of range; allowed: integer >= 1")
    specs = REPORT_SPECS if specs is None else specs
    if base_K is None:
        base_K = _design.place(_check_plant(None), dominant_poles(6.0, 6.0)).K
    base_K = np.asarray(base_K, dtype=float).reshape(4)
    co1 = sample_coefficients(int(runs), spread, seed, params, variant,
                              load=bool(getattr(blocks, "load", False)))
    nx = kx.size
    co = {k: np.tile(v, nx) for k, v in co1.items()}
    K = np.tile(base_K, (nx * runs, 1))
    K[:, 0] = np.repeat(kx, runs)
    shape = (ka.size, nx)
    stable, passed = np.zeros(shape), np.zeros(shape)
    med_os, med_ts = np.full(shape, np.nan), np.full(shape, np.nan)
    bar = _Progress(ka.size, progress, "robustness map")
    for iy, k2 in enumerate(ka):
        K[:, 2] = k2
        b = monte_carlo(K, K[:, 0], n=K.shape[0], spread=spread, seed=seed, reference=amplitude,
                        duration_s=duration_s, rate_hz=rate_hz, params=params, variant=variant,
                        blocks=blocks, coefficients=co)
        m = b.metrics
        ess = m["steady_state_error"]
        with np.errstate(invalid="ignore"):
            ok = (~b.fell) & np.isfinite(ess) & (np.abs(ess) <= 0.25)
            meets = (ok & (m["overshoot_pct"] < specs.overshoot_pct)
                     & (m["settling_time_s"] <= specs.settling_time_s)
                     & (np.abs(ess) <= specs.steady_state_error))
        for ix in range(nx):
            sl = slice(ix * runs, (ix + 1) * runs)
            stable[iy, ix] = ok[sl].mean()
            passed[iy, ix] = meets[sl].mean()
            if ok[sl].any():
                med_os[iy, ix] = float(np.median(m["overshoot_pct"][sl][ok[sl]]))
                med_ts[iy, ix] = float(np.median(m["settling_time_s"][sl][ok[sl]]))
        bar.advance()
    meta = {"spread": float(spread), "seed": int(seed), "rate_hz": float(rate_hz),
            "duration_s": float(duration_s), "amplitude": float(amplitude),
            "blocks": None if blocks is None else blocks.to_dict()}
    return RobustnessMap(kx, ka, base_K, stable, passed, med_os, med_ts, int(runs), meta)


# --- assessing one controller on the realistic loop ---------------------------------------


@dataclass(frozen=True)
class Assessment:
    """One controller on a (realistic) loop: a nominal run and a Monte-Carlo batch.

    Attributes
    ----------
    nominal : StepMetrics
        The run on the nominal plant (Ts, OS relative to the final value; e_ss to the reference).
    fell_nominal : bool
        Whether the nominal spool left the beam.
    runs : int
        Monte-Carlo runs.
    fell_fraction : float
        Fraction of runs whose spool left the beam (1).
    accurate_fraction : float
        Fraction of runs that end within ±``tolerance`` of the reference (1).
    median_abs_error : float
        Median |steady-state error| over the runs that stayed on the beam (fraction of the step).
    median_settling_s : float
        Median settling time over the runs that stayed on the beam (s).
    tolerance : float
        The accuracy band (fraction of the step).
    result : bblab.result.SimResult
        The nominal run itself (for plotting).
    """

    nominal: StepMetrics
    fell_nominal: bool
    runs: int
    fell_fraction: float
    accurate_fraction: float
    median_abs_error: float
    median_settling_s: float
    tolerance: float
    result: object = field(default=None, repr=False, compare=False)

    #: Column titles matching :meth:`row`.
    HEADER = (f"{'controller':26s} {'Ts':>6s} {'OS':>7s} {'e_ss':>7s} {'|u|max':>7s}   "
              f"{'accurate':>8s} {'med |e|':>8s} {'fell':>5s}")

    def row(self, name):
        """One fixed-precision table row: nominal Ts (s), OS (%), e_ss (%), peak |u| (V);
        Monte-Carlo accurate fraction (%), median |e_ss| (%), fell fraction (%).

        Parameters
        ----------
        name : str
            The controller's name (first column, 26 characters).

        Returns
        -------
        str
        """
        m = self.nominal
        if self.fell_nominal:
            nominal = f"{'fell off the beam':>30s}"
        else:
            ess = 100 * m.steady_state_error
            ess = 0.0 if abs(ess) < 0.05 else ess  # no "-0.0"
            nominal = (f"{m.settling_time_s:5.2f}s {m.overshoot_pct:6.1f}% "
                       f"{ess:+6.1f}% {m.peak_control_V:6.2f}V")
        return (f"{name:26s} {nominal}   {100 * self.accurate_fraction:7.0f}% "
                f"{100 * self.median_abs_error:7.1f}% {100 * self.fell_fraction:4.0f}%")


def assess(K, Nbar=None, *, blocks=None, reference=0.05, x0=None, duration_s=5.0, rate_hz=100.0,
           runs=40, spread=0.1, seed=0, tolerance=0.02, params=None, variant="published"):
    """Run one controller on a loop: the nominal plant (:func:`bblab.simulate.simulate`) and
    ``runs`` uncertain plants (:func:`bblab.batch.monte_carlo`).

    Parameters
    ----------
    K : array_like, shape (4,), or bblab.design.StateFeedback
        Gain (V/m, V s/m, V/rad, V s/rad).
    Nbar : float, optional
        Reference gain (V/m); default the StateFeedback's, else K[0]. Pass 0 with integral
        action (``blocks.integral_gain``).
    blocks : bblab.blocks.Blocks, optional
        The loop's blocks (e.g. ``bblab.fit.FITTED.blocks()``).
    reference : float
        Reference position (m).
    x0 : array_like, shape (4,), optional
        Initial state (default at rest at the centre).
    duration_s, rate_hz : float
        Run length (s) and loop rate (Hz).
    runs : int
        Monte-Carlo runs, ≥ 1.
    spread : float
        Relative uniform spread of a, p and b.
    seed : int
        Seed of the parameter draw.
    tolerance : float
        Accuracy band for ``accurate_fraction`` (fraction of the step), > 0.
    params, variant
        The nominal plant.

    Returns
    -------
    Assessment

    Raises
    ------
    ValueError
        Bad runs or tolerance (and whatever the simulator rejects).

    Examples
    --------
    >>> a = assess([13.9274, 3.2497, 0.6386, -0.0069], runs=8, duration_s=3.0)
    >>> a.accurate_fraction, a.fell_fraction, round(a.nominal.overshoot_pct, 1)
    (1.0, 0.0, 3.4)
    """
    from .batch import monte_carlo
    from .simulate import simulate

    if not (isinstance(runs, (int, np.integer)) and runs >= 1):
        raise ValueError(f"runs = {runs!r} is out of range; allowed: integer >= 1")
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"tolerance = {tolerance!r} is out of range; allowed: finite and > 0 (fraction)")
    common = {"reference": reference, "x0": x0, "duration_s": duration_s, "rate_hz": rate_hz,
              "blocks": blocks, "params": params, "variant": variant}
    nominal = simulate(K, Nbar, seed=seed, **common)
    b = monte_carlo(K, Nbar, n=int(runs), spread=spread, seed=seed, **common)
    ok = ~b.fell
    err = np.abs(b.metrics["steady_state_error"])
    ts = b.metrics["settling_time_s"]
    with np.errstate(invalid="ignore"):
        accurate = ok & (err <= tolerance)
    return Assessment(
        nominal=nominal.metrics,
        fell_nominal=bool(nominal.fell),
        runs=int(runs),
        fell_fraction=float(np.mean(b.fell)),
        accurate_fraction=float(np.mean(accurate)),
        median_abs_error=float(np.median(err[ok])) if ok.any() else float("nan"),
        median_settling_s=float(np.median(ts[ok])) if ok.any() else float("nan"),
        tolerance=float(tolerance),
        result=nominal,
    )


# --- the widget ------------------------------------------------------------------------------


def tuner(mode="poles", *, sys=None, specs=None, amplitude=0.05, horizon_s=3.0,
          continuous_update=False):
    """An ipywidgets tuner: sliders for the dominant poles or for K, a live step with the
    spec bands, the metrics and the pass/fail verdict.

    The sliders call :func:`step_for_poles` (or :func:`step_for_gains`) and
    :func:`evaluate_specs`; nothing is computed here that a headless cell cannot call.

    Parameters
    ----------
    mode : {"poles", "gains"}
        Sliders for σ, ω and the two fast poles, or for the four entries of K.
    sys : control.StateSpace, optional
        Continuous plant (default ``bblab.model.linear()``).
    specs : Specs, optional
        Default :data:`REPORT_SPECS`.
    amplitude : float
        Step size (m).
    horizon_s : float
        Length of the plotted response (s).
    continuous_update : bool
        Recompute while a slider is dragged (True) or on release (False).

    Returns
    -------
    ipywidgets.VBox
        The widget; its ``.sliders`` (dict name → slider), ``.verdict`` (the current
        :class:`SpecVerdict`), ``.result`` (the current :class:`TuningStep`) and
        ``.update()`` are there for scripting and tests.

    Raises
    ------
    ValueError
        An unknown mode.

    Examples
    --------
    >>> w = tuner("gains")
    >>> sorted(w.sliders)
    ['K0', 'K1', 'K2', 'K3']
    >>> w.sliders["K2"].value = 5.0
    >>> w.verdict.passed
    False
    """
    import ipywidgets as widgets

    if mode not in ("poles", "gains"):
        raise ValueError(f"mode = {mode!r} is not allowed; allowed: ['poles', 'gains']")
    sys = _check_plant(sys)
    specs = REPORT_SPECS if specs is None else specs
    style = {"description_width": "9em"}
    layout = widgets.Layout(width="30em")

    def slider(desc, value, lo, hi, step, fmt=".2f"):
        return widgets.FloatSlider(value=value, min=lo, max=hi, step=step, description=desc,
                                   readout_format=fmt, continuous_update=continuous_update,
                                   style=style, layout=layout)

    base = _design.place(sys, dominant_poles(6.0, 6.0))
    if mode == "poles":
        sliders = {
            "sigma": slider("σ (1/s)", 6.0, 0.5, 20.0, 0.1),
            "omega": slider("ω (rad/s)", 6.0, 0.0, 20.0, 0.1),
            "p3": slider("pole 3 (1/s)", FAST_POLES[0], -100.0, -1.0, 1.0, ".0f"),
            "p4": slider("pole 4 (1/s)", FAST_POLES[1], -150.0, -1.0, 1.0, ".0f"),
        }
    else:
        K = base.K
        sliders = {
            "K0": slider("K₀ (V/m)", round(K[0], 3), 0.0, 40.0, 0.01, ".3f"),
            "K1": slider("K₁ (V s/m)", round(K[1], 3), 0.0, 10.0, 0.01, ".3f"),
            "K2": slider("K₂ (V/rad)", round(K[2], 4), -1.0, 6.0, 0.001, ".4f"),
            "K3": slider("K₃ (V s/rad)", round(K[3], 4), -0.05, 0.05, 0.0001, ".4f"),
        }
    text = widgets.HTML()
    out = widgets.Output()
    box = widgets.VBox([widgets.HBox([widgets.VBox(list(sliders.values())), text]), out])

    def compute():
        v = {k: s.value for k, s in sliders.items()}
        if mode == "poles":
            return step_for_poles(v["sigma"], v["omega"], fast=(v["p3"], v["p4"]), sys=sys,
                                  amplitude=amplitude, horizon_s=horizon_s)
        return step_for_gains([v["K0"], v["K1"], v["K2"], v["K3"]], sys=sys, amplitude=amplitude,
                              horizon_s=horizon_s)

    def update(*_):
        try:
            res = compute()
        except ValueError as e:  # e.g. a pole set place() refuses
            text.value = f"<pre>{e}</pre>"
            return
        verdict = evaluate_specs(res, specs)
        box.result, box.verdict = res, verdict
        k = ", ".join(f"{g:.4g}" for g in res.K)
        text.value = f"<pre>K = [{k}]\nNbar = {res.Nbar:.4g} V/m\n\n{verdict.summary()}</pre>"
        _redraw(out, res, specs)

    for s in sliders.values():
        s.observe(update, names="value")
    box.sliders, box.update = sliders, update
    update()
    return box


def _redraw(out, res, specs):
    """Draw the step into an Output widget (inline backends need a fresh figure each time)."""
    import matplotlib.pyplot as plt

    try:
        from IPython import get_ipython
        from IPython.display import clear_output, display
    except ImportError:  # pragma: no cover - ipywidgets depends on IPython
        return
    if get_ipython() is None:
        return  # headless (a script or a test): nothing to show
    with out:
        clear_output(wait=True)
        fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5), height_ratios=(2, 1))
        res.plot(axes, specs)
        fig.tight_layout()
        display(fig)
        plt.close(fig)
