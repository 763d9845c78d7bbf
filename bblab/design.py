# design.py - controller and estimator design: ranks, specs to poles, place/acker, Nbar, LQR, observers
"""Controller and estimator design for the ball and beam (report §III, and past it).

Everything LTI goes through python-control (``ctrb``, ``obsv``, ``place``, ``acker``,
``lqr``, ``lqe``, ``c2d``, ``dlqr``); this module adds the checks, the report's
reasoning and result objects.

* :func:`controllability`, :func:`observability`: the matrices and their ranks.
* :func:`specs_to_poles`: ζ from %OS and ω_n from a 2 % settling time. The report's
  4.33 % and 0.8 s give −5 ± 5j; :func:`spec_check` shows that with the extra poles at
  −20 and −60 the full loop then settles in 0.911 s, which is why it moved to −6 ± 6j
  (0.769 s).
* :func:`place`: pole placement (``control.place``, ``control.acker`` for repeated poles),
  returning a :class:`StateFeedback` with K, Nbar = −1/(C(A−BK)⁻¹B) and its step.
* :func:`lqr_bryson`, :func:`dlqr_bryson`: LQR with Bryson's rule, continuous and at the
  loop rate.
* :func:`place_integral`: integral action through an augmented state.
* :func:`luenberger`, :func:`kalman`, :func:`discrete_observer`: a Luenberger observer,
  a steady-state Kalman filter (the report's future work) and a current estimator at the
  loop rate; they live in :mod:`bblab.estimators` and are reachable from here.
* :func:`sampled_loop`: the closed loop at the sample rate (ZOH plant, true-state or
  filtered-difference velocities, optional one-sample delay, observer or integral),
  with its spectral radius: 1.056 at 10 Hz and 0.941 at 100 Hz for the report's K.
  It lives in :mod:`bblab.sampled` and is reachable from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np

from .metrics import StepMetrics, step_metrics

__all__ = [
    "ClosedLoopStep",
    "DominantPoles",
    "IntegralFeedback",
    "RankCheck",
    "StateFeedback",
    "bryson_weights",
    "check_poles",
    "closest_lqr",
    "controllability",
    "discretize",
    "dlqr_bryson",
    "integral_augment",
    "lqr_bryson",
    "observability",
    "place",
    "place_integral",
    "reference_gain",
    "return_difference",
    "spec_check",
    "specs_to_poles",
]

# Observers live in bblab.estimators and the sampled-data loop in bblab.sampled (each is its
# own concept); they are reachable from here too, loaded on first use (PEP 562) so that
# those modules can import this one without a cycle.
_ELSEWHERE = {
    "Observer": "estimators",
    "luenberger": "estimators",
    "kalman": "estimators",
    "discrete_observer": "estimators",
    "MEASURED_OUTPUTS": "estimators",
    "SampledLoop": "sampled",
    "sampled_loop": "sampled",
}


def __getattr__(name):
    if name in _ELSEWHERE:
        import importlib

        return getattr(importlib.import_module(f".{_ELSEWHERE[name]}", __package__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _sys(sys):
    if not isinstance(sys, control.StateSpace):
        raise TypeError(f"sys must be a control.StateSpace, got {type(sys).__name__}")
    return sys


# --- controllability / observability --------------------------------------------------------


@dataclass(frozen=True)
class RankCheck:
    """A controllability or observability matrix and its rank.

    Attributes
    ----------
    matrix : numpy.ndarray
        The matrix (n × n·m for controllability, n·p × n for observability).
    rank : int
        Its numerical rank.
    n : int
        Number of states.
    full : bool
        ``rank == n``.
    """

    matrix: np.ndarray
    rank: int
    n: int

    @property
    def full(self):
        return self.rank == self.n


def controllability(sys):
    """The controllability matrix [B AB A²B …] and its rank.

    Parameters
    ----------
    sys : control.StateSpace

    Returns
    -------
    RankCheck

    Raises
    ------
    TypeError
        If ``sys`` is not a StateSpace.

    Examples
    --------
    >>> from bblab import model
    >>> c = controllability(model.linear())
    >>> c.rank, c.full
    (4, True)
    """
    sys = _sys(sys)
    M = control.ctrb(sys.A, sys.B)
    return RankCheck(M, int(np.linalg.matrix_rank(M)), sys.nstates)


def observability(sys, C=None):
    """The observability matrix [C; CA; CA²; …] and its rank.

    Parameters
    ----------
    sys : control.StateSpace
    C : array_like, optional
        Output matrix to use instead of ``sys.C`` (e.g. :data:`MEASURED_OUTPUTS`).

    Returns
    -------
    RankCheck

    Examples
    --------
    >>> from bblab import model
    >>> observability(model.linear()).rank
    4
    """
    sys = _sys(sys)
    C = sys.C if C is None else np.atleast_2d(np.asarray(C, dtype=float))
    M = control.obsv(sys.A, C)
    return RankCheck(M, int(np.linalg.matrix_rank(M)), sys.nstates)


# --- specs to poles -------------------------------------------------------------------------


@dataclass(frozen=True)
class DominantPoles:
    """A dominant second-order pole pair from time-domain specs.

    Attributes
    ----------
    overshoot_pct : float
        The %OS spec (%).
    settling_time_s : float
        The settling-time spec (s).
    zeta : float
        Damping ratio (1).
    wn : float
        Natural frequency (rad/s).
    sigma : float
        ζ·ω_n, the real-part magnitude (1/s).
    wd : float
        ω_n·√(1−ζ²), the damped frequency (rad/s).
    poles : tuple of complex
        −σ ± j·ω_d.
    """

    overshoot_pct: float
    settling_time_s: float
    zeta: float
    wn: float
    sigma: float
    wd: float
    poles: tuple


def specs_to_poles(overshoot_pct, settling_time_s, *, band=0.02, rule="4/sigma"):
    """Dominant poles from a percent overshoot and a settling time.

    ζ = −ln(OS)/√(π² + ln²(OS)); the settling time fixes σ = ζ·ω_n:
    ``rule="4/sigma"`` (the textbook Ts ≈ 4/σ for 2 %, which the report used) or
    ``rule="envelope"`` (Ts = −ln(band·√(1−ζ²))/σ, the exact envelope).

    Parameters
    ----------
    overshoot_pct : float
        Percent overshoot, 0 < OS < 100 (%).
    settling_time_s : float
        Settling time, > 0 (s).
    band : float
        Settling band (fraction), used by ``rule="envelope"``; the 4/σ rule is for 2 %.
    rule : {"4/sigma", "envelope"}

    Returns
    -------
    DominantPoles

    Raises
    ------
    ValueError
        Specs out of range, or an unknown rule.

    Examples
    --------
    >>> d = specs_to_poles(4.33, 0.8)
    >>> round(d.zeta, 4), [complex(round(p.real, 2), round(p.imag, 2)) for p in d.poles]
    (0.7069, [(-5+5j), (-5-5j)])
    """
    if not (0 < overshoot_pct < 100):
        raise ValueError(
            f"overshoot_pct = {overshoot_pct!r} is out of range; allowed: 0 < OS < 100 (%)"
        )
    if not (settling_time_s > 0 and np.isfinite(settling_time_s)):
        raise ValueError(
            f"settling_time_s = {settling_time_s!r} is out of range; allowed: finite and > 0 (s)"
        )
    L = np.log(overshoot_pct / 100.0)
    zeta = float(-L / np.sqrt(np.pi**2 + L**2))
    if rule == "4/sigma":
        sigma = 4.0 / settling_time_s
    elif rule == "envelope":
        sigma = float(-np.log(band * np.sqrt(1 - zeta**2)) / settling_time_s)
    else:
        raise ValueError(f"rule = {rule!r} is not allowed; allowed: ['4/sigma', 'envelope']")
    wn = sigma / zeta
    wd = wn * np.sqrt(1 - zeta**2)
    return DominantPoles(
        float(overshoot_pct),
        float(settling_time_s),
        zeta,
        float(wn),
        float(sigma),
        float(wd),
        (complex(-sigma, wd), complex(-sigma, -wd)),
    )


def check_poles(poles, n):
    """Validate a desired pole set: n finite values, closed under conjugation.

    Parameters
    ----------
    poles : sequence of complex
        Desired closed-loop poles.
    n : int
        Number required (the state dimension).

    Returns
    -------
    numpy.ndarray
        The poles as a complex array.

    Raises
    ------
    ValueError
        Wrong count, a non-finite value, or a complex pole without its conjugate.

    Examples
    --------
    >>> check_poles([-6+6j, -6-6j, -20, -60], 4).size
    4
    >>> check_poles([-6+6j, -6-5j, -20, -60], 4)
    Traceback (most recent call last):
    ...
    ValueError: poles = [(-6+6j), (-6-5j), (-20+0j), (-60+0j)] are not a conjugate set: (-6+6j) has no conjugate partner; allowed: real poles and complex-conjugate pairs
    """
    try:
        p = np.asarray(list(poles), dtype=complex).ravel()
    except (TypeError, ValueError):
        raise ValueError(
            f"poles = {poles!r} are not numbers; allowed: {n} real or complex values"
        ) from None
    shown = [complex(v) for v in p]
    if p.size != n:
        raise ValueError(
            f"poles = {shown} has {p.size} values; allowed: exactly {n} (one per state)"
        )
    if not np.isfinite(p).all():
        raise ValueError(f"poles = {shown} contain a non-finite value; allowed: finite values")
    tol = 1e-9 * max(1.0, float(np.max(np.abs(p))))
    unmatched = list(p[np.abs(p.imag) > tol])
    while unmatched:
        q = unmatched.pop(0)
        d = [abs(np.conj(q) - r) for r in unmatched]
        if not d or min(d) > tol:
            raise ValueError(
                f"poles = {shown} are not a conjugate set: {complex(q)} has no conjugate "
                "partner; allowed: real poles and complex-conjugate pairs"
            )
        unmatched.pop(int(np.argmin(d)))
    return np.where(np.abs(p.imag) > tol, p, p.real + 0j)


def _has_repeated(p):
    tol = 1e-6 * max(1.0, float(np.max(np.abs(p))))
    return any(np.sum(np.abs(p - q) < tol) > 1 for q in p)


# --- state feedback -------------------------------------------------------------------------


def reference_gain(sys, K):
    """The reference gain Nbar that makes the DC gain from r to y one.

    Continuous time: Nbar = −1/(C(A−BK)⁻¹B). Discrete time (``sys.dt`` set):
    Nbar = 1/(C(I−(A−BK))⁻¹B). For the ball and beam (an integrator chain) it equals K[0].

    Parameters
    ----------
    sys : control.StateSpace
        SISO plant.
    K : array_like, shape (n,) or (1, n)
        State-feedback gain (V per state unit).

    Returns
    -------
    float
        Nbar (V per m).

    Raises
    ------
    ValueError
        If the closed loop has no finite DC gain or a zero one.

    Examples
    --------
    >>> from bblab import model
    >>> round(reference_gain(model.linear(), [13.9274, 3.2497, 0.6386, -0.0069]), 4)
    13.9274
    """
    sys = _sys(sys)
    K = np.atleast_2d(np.asarray(K, dtype=float))
    if K.shape != (1, sys.nstates):
        raise ValueError(f"K has shape {K.shape}; allowed: ({sys.nstates},) or (1, {sys.nstates})")
    Acl = sys.A - sys.B @ K
    M = (np.eye(sys.nstates) - Acl) if sys.isdtime() else -Acl
    try:
        dc = float((sys.C[:1] @ np.linalg.solve(M, sys.B))[0, 0])
    except np.linalg.LinAlgError:
        raise ValueError(
            "the closed loop A−BK has a pole at s=0 (z=1); Nbar is undefined"
        ) from None
    if dc == 0 or not np.isfinite(dc):
        raise ValueError(f"the closed loop's DC gain is {dc}; Nbar is undefined")
    return 1.0 / dc


@dataclass(frozen=True)
class ClosedLoopStep:
    """A closed-loop step response.

    Attributes
    ----------
    time : numpy.ndarray
        Time (s).
    position : numpy.ndarray
        Output x (m).
    control : numpy.ndarray
        Control u (V).
    reference : float
        The step size (m).
    metrics : StepMetrics
    """

    time: np.ndarray
    position: np.ndarray
    control: np.ndarray
    reference: float
    metrics: StepMetrics


@dataclass(frozen=True)
class StateFeedback:
    """A state-feedback design u = Nbar·r − K·x.

    Attributes
    ----------
    K : numpy.ndarray, shape (n,)
        Gain (V per state unit: V/m, V s/m, V/rad, V s/rad).
    Nbar : float
        Reference gain (V/m).
    poles : numpy.ndarray
        Closed-loop poles, eig(A − BK), sorted.
    method : str
        ``"place"``, ``"acker"``, ``"lqr"`` or ``"dlqr"``.
    sys : control.StateSpace
        The plant it was designed for.
    Q, R : numpy.ndarray or None
        The LQR weights, when ``method`` is an LQR.
    """

    K: np.ndarray
    Nbar: float
    poles: np.ndarray
    method: str
    sys: control.StateSpace = field(repr=False)
    Q: np.ndarray | None = field(default=None, repr=False)
    R: np.ndarray | None = field(default=None, repr=False)

    def closed_loop(self, nbar=True):
        """The closed loop from r (m) to outputs [x (m), u (V)].

        Parameters
        ----------
        nbar : bool
            Include the reference gain (False: u = r − K·x, as the report's first step).

        Returns
        -------
        control.StateSpace
        """
        s = self.sys
        N = self.Nbar if nbar else 1.0
        K = self.K[None, :]
        return control.ss(
            s.A - s.B @ K,
            s.B * N,
            np.vstack([s.C[:1], -K]),
            [[0.0], [N]],
            s.dt,
            inputs=["r"],
            outputs=["x", "u"],
        )

    def step(self, amplitude=0.05, t=None, *, nbar=True, band=0.02):
        """Step response of the closed loop and its metrics.

        Parameters
        ----------
        amplitude : float
            Step size (m); the report used 0.05 m.
        t : array_like, optional
            Time grid (s). Default: 30001 points over max(3 s, 10/σ_min) in continuous
            time, or 3 s of samples in discrete time.
        nbar : bool
            Include Nbar.
        band : float
            Settling band (fraction).

        Returns
        -------
        ClosedLoopStep
        """
        cl = self.closed_loop(nbar)
        if t is None:
            if cl.isdtime():
                t = np.arange(0, round(3.0 / cl.dt) + 1) * cl.dt
            else:
                sig = float(np.min(np.abs(self.poles.real))) if np.all(self.poles.real < 0) else 1.0
                t = np.linspace(0.0, max(3.0, 10.0 / max(sig, 1e-3)), 30001)
        t = np.asarray(t, dtype=float)
        resp = control.step_response(cl, t)
        y = amplitude * np.asarray(resp.outputs[0]).reshape(-1)
        u = amplitude * np.asarray(resp.outputs[1]).reshape(-1)
        m = step_metrics(t, y, amplitude, u, band, y0=0.0)
        return ClosedLoopStep(t, y, u, float(amplitude), m)


def place(sys, poles, *, method="auto"):
    """Pole placement: K such that eig(A − BK) are the desired poles, plus Nbar.

    Parameters
    ----------
    sys : control.StateSpace
        The plant (e.g. ``bblab.model.linear()``).
    poles : sequence of complex
        Desired closed-loop poles: one per state, real or in conjugate pairs.
    method : {"auto", "place", "acker"}
        ``"auto"`` uses ``control.place`` and falls back to ``control.acker`` when a
        pole is repeated (``place`` refuses a multiplicity above rank B).

    Returns
    -------
    StateFeedback

    Raises
    ------
    ValueError
        Wrong pole count, a non-conjugate set, an uncontrollable plant, or an unknown method.

    Examples
    --------
    >>> from bblab import model
    >>> d = place(model.linear(), [-6+6j, -6-6j, -20, -60])
    >>> [round(float(k), 4) for k in d.K], round(d.Nbar, 4)
    ([13.9274, 3.2497, 0.6386, -0.0069], 13.9274)
    """
    sys = _sys(sys)
    K, method = _place_gain(sys, poles, method)
    return StateFeedback(
        K, reference_gain(sys, K), _sorted(np.linalg.eigvals(sys.A - sys.B @ K[None])), method, sys
    )


def _place_gain(sys, poles, method):
    p = check_poles(poles, sys.nstates)
    if method not in ("auto", "place", "acker"):
        raise ValueError(f"method = {method!r} is not allowed; allowed: ['auto', 'place', 'acker']")
    if not controllability(sys).full:
        raise ValueError("the plant is not controllable (rank ctrb < n); poles cannot be placed")
    if method == "auto":
        method = "acker" if (_has_repeated(p) and sys.ninputs == 1) else "place"
    if method == "acker":
        if sys.ninputs != 1:
            raise ValueError(f"acker needs a single-input plant; this one has {sys.ninputs} inputs")
        K = np.asarray(control.acker(sys.A, sys.B, p), dtype=float)
    else:
        K = np.asarray(control.place(sys.A, sys.B, p), dtype=float)
    return K.reshape(-1), method


def _sorted(p):
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, -p.real))]


def spec_check(sys, poles, overshoot_pct, settling_time_s, *, amplitude=0.05, band=0.02):
    """Place the poles, simulate the full loop, and say whether it meets the specs.

    This is the report's reasoning: −5 ± 5j meets 4.33 % but settles in 0.911 s
    (about 0.1 s too slow) because of the poles at −20 and −60; −6 ± 6j meets both.

    Parameters
    ----------
    sys : control.StateSpace
    poles : sequence of complex
    overshoot_pct, settling_time_s : float
        The specs (%, s).
    amplitude : float
        Step size (m).
    band : float
        Settling band.

    Returns
    -------
    dict
        ``{"poles", "K", "overshoot_pct", "settling_time_s", "meets_overshoot", "meets_settling"}``.

    Examples
    --------
    >>> from bblab import model
    >>> r = spec_check(model.linear(), [-5+5j, -5-5j, -20, -60], 4.33, 0.8)
    >>> round(r["settling_time_s"], 3), r["meets_overshoot"], r["meets_settling"]
    (0.911, True, False)
    """
    d = place(sys, poles)
    m = d.step(amplitude, band=band).metrics
    return {
        "poles": [complex(v) for v in d.poles],
        "K": d.K.tolist(),
        "overshoot_pct": m.overshoot_pct,
        "settling_time_s": m.settling_time_s,
        "meets_overshoot": bool(m.overshoot_pct < overshoot_pct),
        "meets_settling": bool(m.settling_time_s <= settling_time_s),
    }


# --- LQR ------------------------------------------------------------------------------------


def bryson_weights(x_max, u_max):
    """Bryson's rule: Q = diag(1/x_max²), R = 1/u_max².

    Parameters
    ----------
    x_max : sequence of float
        Largest acceptable excursion of each state (m, m/s, rad, rad/s), > 0.
    u_max : float or sequence of float
        Largest acceptable control (V), > 0.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Q (n × n) and R (m × m).

    Raises
    ------
    ValueError
        A non-positive or non-finite limit.

    Examples
    --------
    >>> Q, R = bryson_weights([0.05, 0.5, 0.5, 10.0], 12.0)
    >>> round(float(Q[0, 0]), 6), round(float(R[0, 0]), 5)
    (400.0, 0.00694)
    """
    x = np.atleast_1d(np.asarray(x_max, dtype=float))
    u = np.atleast_1d(np.asarray(u_max, dtype=float))
    for name, v in (("x_max", x), ("u_max", u)):
        if not (np.all(np.isfinite(v)) and np.all(v > 0)):
            raise ValueError(f"{name} = {v.tolist()} is out of range; allowed: finite and > 0")
    return np.diag(1.0 / x**2), np.diag(1.0 / u**2)


#: Default Bryson limits: 5 cm, 0.5 m/s, 0.5 rad (≈ 29°, the report saw 30°), 10 rad/s; 12 V.
BRYSON_DEFAULT = ((0.05, 0.5, 0.5, 10.0), 12.0)


def lqr_bryson(sys, x_max=BRYSON_DEFAULT[0], u_max=BRYSON_DEFAULT[1]):
    """Continuous LQR with Bryson's-rule weights (``control.lqr``).

    Parameters
    ----------
    sys : control.StateSpace
    x_max : sequence of float
        State limits (m, m/s, rad, rad/s).
    u_max : float
        Control limit (V).

    Returns
    -------
    StateFeedback
        ``method="lqr"``, with ``Q`` and ``R``.

    Examples
    --------
    >>> from bblab import model
    >>> d = lqr_bryson(model.linear())
    >>> bool(np.all(d.poles.real < 0)), round(float(d.Nbar / d.K[0]), 6)
    (True, 1.0)
    """
    sys = _sys(sys)
    Q, R = bryson_weights(x_max, u_max)
    if Q.shape[0] != sys.nstates:
        raise ValueError(f"x_max has {Q.shape[0]} entries; allowed: {sys.nstates} (one per state)")
    K, _, E = control.lqr(sys, Q, R)
    K = np.asarray(K, dtype=float).reshape(-1)
    return StateFeedback(K, reference_gain(sys, K), _sorted(E), "lqr", sys, Q, R)


def return_difference(sys, K, omega=None):
    """min over ω of |1 + K(jωI − A)⁻¹B|, the return difference of a state-feedback loop.

    Kalman's inverse-optimality test: a SISO gain K is the LQR gain for *some* Q ⪰ 0,
    R > 0 only if this is ≥ 1 at every frequency. For both of the report's K it is about
    0.66 (near 40 rad/s), so no LQR reproduces them exactly: the report's "very close"
    can only be approximate (see :func:`closest_lqr`).

    Parameters
    ----------
    sys : control.StateSpace
        SISO continuous plant.
    K : array_like, shape (n,)
        State-feedback gain.
    omega : array_like, optional
        Frequencies (rad/s); default 20000 points log-spaced over 1e-2 … 1e4.

    Returns
    -------
    (float, float)
        The minimum and the frequency where it occurs (rad/s).

    Examples
    --------
    >>> from bblab import model
    >>> m, w = return_difference(model.linear(), [13.9274, 3.2497, 0.6386, -0.0069])
    >>> round(m, 2), m < 1
    (0.66, True)
    """
    sys = _sys(sys)
    K = np.asarray(K, dtype=float).reshape(1, -1)
    w = np.logspace(-2, 4, 20000) if omega is None else np.asarray(omega, dtype=float)
    L = control.ss(sys.A, sys.B, K, [[0.0]])
    mag = np.abs(1.0 + np.asarray(L(1j * w)).reshape(-1))
    i = int(np.argmin(mag))
    return float(mag[i]), float(w[i])


def closest_lqr(sys, K, R=1.0):
    """The LQR with a diagonal Q whose gain comes closest to K (least squares on log Q).

    Parameters
    ----------
    sys : control.StateSpace
    K : array_like, shape (n,)
        Target gain, e.g. the report's place() result.
    R : float
        Control weight (1/V²).

    Returns
    -------
    (StateFeedback, numpy.ndarray)
        The LQR design and the relative error (K_lqr − K)/|K| per entry.

    Examples
    --------
    >>> from bblab import model
    >>> d, err = closest_lqr(model.linear(), [13.9274, 3.2497, 0.6386, -0.0069])
    >>> bool(np.max(np.abs(err)) > 0.2), bool(d.K[3] > 0)
    (True, True)
    """
    from scipy.optimize import least_squares

    sys = _sys(sys)
    K = np.asarray(K, dtype=float).reshape(-1)
    Rm = np.atleast_2d(float(R))

    def gain(lq):
        return np.asarray(control.lqr(sys.A, sys.B, np.diag(np.exp(lq)), Rm)[0]).reshape(-1)

    res = least_squares(lambda lq: (gain(lq) - K) / np.abs(K), np.log(K**2 * float(R)), method="lm")
    Q = np.diag(np.exp(res.x))
    Kl, _, E = control.lqr(sys, Q, Rm)
    Kl = np.asarray(Kl, dtype=float).reshape(-1)
    fb = StateFeedback(Kl, reference_gain(sys, Kl), _sorted(E), "lqr", sys, Q, Rm)
    return fb, (Kl - K) / np.abs(K)


def discretize(sys, rate_hz, method="zoh"):
    """The plant sampled at the loop rate (``control.c2d``, zero-order hold by default).

    Parameters
    ----------
    sys : control.StateSpace
    rate_hz : float
        Sample rate (Hz), > 0.
    method : str
        ``control.c2d`` method.

    Returns
    -------
    control.StateSpace
        Discrete time, ``dt = 1/rate_hz``.

    Examples
    --------
    >>> from bblab import model
    >>> round(discretize(model.linear(), 100).dt, 3)
    0.01
    """
    if not (rate_hz > 0 and np.isfinite(rate_hz)):
        raise ValueError(f"rate_hz = {rate_hz!r} is out of range; allowed: finite and > 0 (Hz)")
    return control.c2d(_sys(sys), 1.0 / rate_hz, method)


def dlqr_bryson(sys, rate_hz=100.0, x_max=BRYSON_DEFAULT[0], u_max=BRYSON_DEFAULT[1]):
    """Discrete LQR at the loop rate: ``control.dlqr`` on the ZOH plant, Bryson weights.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous plant.
    rate_hz : float
        Loop rate (Hz).
    x_max, u_max
        As :func:`lqr_bryson`.

    Returns
    -------
    StateFeedback
        ``method="dlqr"``; ``sys`` is the discrete plant and ``poles`` are in z.

    Examples
    --------
    >>> from bblab import model
    >>> d = dlqr_bryson(model.linear(), 100)
    >>> bool(np.all(np.abs(d.poles) < 1))
    True
    """
    sysd = discretize(sys, rate_hz)
    Q, R = bryson_weights(x_max, u_max)
    K, _, E = control.dlqr(sysd, Q, R)
    K = np.asarray(K, dtype=float).reshape(-1)
    return StateFeedback(K, reference_gain(sysd, K), _sorted(E), "dlqr", sysd, Q, R)


# --- integral action ------------------------------------------------------------------------


@dataclass(frozen=True)
class IntegralFeedback:
    """State feedback with integral action: u = −K·x + Ki·z, ż = r − y.

    Attributes
    ----------
    K : numpy.ndarray, shape (n,)
        State gain (V per state unit).
    Ki : float
        Integral gain (V per m·s).
    poles : numpy.ndarray
        Closed-loop poles of the augmented loop.
    sys : control.StateSpace
        The augmented plant (states + ``x_int``).
    """

    K: np.ndarray
    Ki: float
    poles: np.ndarray
    sys: control.StateSpace = field(repr=False)

    def closed_loop(self):
        """Closed loop from r (m) to [x (m), u (V)], augmented state.

        Returns
        -------
        control.StateSpace
        """
        Aa, Ba, Ca = self.sys.A, self.sys.B, self.sys.C
        Ka = np.concatenate([self.K, [-self.Ki]])[None, :]
        n = Aa.shape[0]
        Br = np.zeros((n, 1))
        Br[-1, 0] = 1.0
        return control.ss(
            Aa - Ba @ Ka,
            Br,
            np.vstack([Ca[:1], -Ka]),
            [[0.0], [0.0]],
            inputs=["r"],
            outputs=["x", "u"],
        )


def integral_augment(sys):
    """The plant augmented with the integral of the tracking error, z = ∫(r − y) dt.

    Parameters
    ----------
    sys : control.StateSpace
        SISO continuous plant.

    Returns
    -------
    control.StateSpace
        States ``(*sys states, "x_int")``; A_a = [[A, 0], [−C, 0]], B_a = [B; 0],
        C_a = [C, 0] (the r input enters separately, see :meth:`IntegralFeedback.closed_loop`).

    Examples
    --------
    >>> from bblab import model
    >>> integral_augment(model.linear()).nstates
    5
    """
    sys = _sys(sys)
    n = sys.nstates
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = sys.A
    Aa[n, :n] = -sys.C[0]
    Ba = np.vstack([sys.B, [[0.0]]])
    Ca = np.hstack([sys.C[:1], [[0.0]]])
    return control.ss(
        Aa,
        Ba,
        Ca,
        [[0.0]],
        states=list(sys.state_labels) + ["x_int"],
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels)[:1],
    )


def place_integral(sys, poles, *, method="auto"):
    """Pole placement with integral action (n + 1 poles).

    Parameters
    ----------
    sys : control.StateSpace
    poles : sequence of complex
        n + 1 desired poles.
    method : {"auto", "place", "acker"}

    Returns
    -------
    IntegralFeedback

    Raises
    ------
    ValueError
        As :func:`place`, with n + 1 required poles.

    Examples
    --------
    >>> from bblab import model
    >>> d = place_integral(model.linear(), [-6+6j, -6-6j, -20, -60, -4])
    >>> bool(d.Ki > 0)
    True
    """
    aug = integral_augment(sys)
    Ka, _ = _place_gain(aug, poles, method)
    poles_cl = _sorted(np.linalg.eigvals(aug.A - aug.B @ Ka[None]))
    return IntegralFeedback(Ka[:-1].copy(), float(-Ka[-1]), poles_cl, aug)
