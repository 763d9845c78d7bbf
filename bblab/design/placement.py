# placement.py - state feedback by pole placement: ranks, pole sets, Nbar, StateFeedback, place/acker
"""State feedback by pole placement (report §III).

* :func:`controllability`, :func:`observability`: the matrices and their ranks.
* :func:`check_poles`: a desired pole set, validated (one per state, finite, closed under
  conjugation).
* :func:`reference_gain`: Nbar = −1/(C(A−BK)⁻¹B), which makes the DC gain from r to x one.
* :func:`place`: ``control.place`` (``control.acker`` for repeated poles), returning a
  :class:`StateFeedback` with K, Nbar and its step (a :class:`ClosedLoopStep`).
* :func:`discretize`: the plant at the loop rate (``control.c2d``, ZOH), where the discrete
  designs start (:func:`bblab.design.lqr.dlqr_bryson`, :func:`bblab.design.estimators.discrete_observer`,
  :func:`bblab.design.sampled.sampled_loop`).
* :func:`single_threaded`: keeps small linear algebra (this model's 4×4 and 5×5 matrices) off
  BLAS's threads, which on a busy machine make ``scipy.linalg.expm`` of a 5×5 matrix wait
  milliseconds for threads that a microsecond-sized product does not need.

:class:`StateFeedback` is also what the LQR designs of :mod:`bblab.design.lqr` return. Everything
here is reachable as ``bblab.design.<name>``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import control
import numpy as np

from ..core.metrics import StepMetrics, step_metrics

__all__ = [
    "ClosedLoopStep",
    "RankCheck",
    "StateFeedback",
    "check_poles",
    "controllability",
    "discretize",
    "observability",
    "place",
    "reference_gain",
    "single_threaded",
]


# --- small linear algebra off BLAS threads ----------------------------------------------------

_BLAS = {}
_BLAS_LOCK = threading.Lock()


def _blas_controller():
    """threadpoolctl's controller of the loaded BLAS libraries (None without threadpoolctl)."""
    if "controller" not in _BLAS:
        with _BLAS_LOCK:
            if "controller" not in _BLAS:
                try:
                    import scipy.linalg  # noqa: F401  (load scipy's BLAS before the snapshot)
                    from threadpoolctl import ThreadpoolController
                except ImportError:
                    _BLAS["controller"] = None
                else:
                    _BLAS["controller"] = ThreadpoolController()
    return _BLAS["controller"]


class single_threaded:  # noqa: N801 - used like a function: ``with single_threaded():``
    """Run BLAS single-threaded inside a ``with`` block (or a decorated function).

    For the small matrices of this lab (4×4, 5×5: ``expm``, products, ``eigvals``,
    ``solve``) one thread is fastest; with BLAS's default of one thread per core, a call
    may wait milliseconds for threads on a loaded machine (issue 12: 16 ms against 61 µs for
    one ``expm``). The limit is threadpoolctl's (about 10 µs to set and restore); it applies
    to the whole process while the block runs. Without threadpoolctl it does nothing.

    Examples
    --------
    >>> import numpy as np, scipy.linalg
    >>> with single_threaded():
    ...     E = scipy.linalg.expm(np.zeros((5, 5)))
    >>> float(E[0, 0])
    1.0
    """

    def __init__(self):
        self._limits = []

    def __enter__(self):
        ctl = _blas_controller()
        self._limits.append(None if ctl is None else ctl.limit(limits=1, user_api="blas"))
        return self

    def __exit__(self, *exc):
        limit = self._limits.pop()
        if limit is not None:
            limit.restore_original_limits()
        return False

    def __call__(self, func):
        import functools

        @functools.wraps(func)
        def wrapper(*args, **kwargs):
            with single_threaded():
                return func(*args, **kwargs)

        return wrapper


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
        Output matrix to use instead of ``sys.C`` (e.g. :data:`bblab.design.estimators.MEASURED_OUTPUTS`).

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


# --- pole sets ------------------------------------------------------------------------------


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

    @property
    def unstable_poles(self):
        """The closed-loop poles that are not asymptotically stable.

        Continuous time: Re(s) >= 0; discrete time: |z| >= 1.  A pole within round-off of
        the boundary (1e-9 relative to the largest pole) counts as unstable, since
        eig(A − BK) cannot tell it from one just outside.

        Returns
        -------
        numpy.ndarray of complex
            Empty for a stable loop.

        Examples
        --------
        >>> from bblab import model
        >>> place(model.linear(), [5, -6, -20, -60]).unstable_poles
        array([5.+0.j])
        """
        p = np.asarray(self.poles, dtype=complex)
        tol = 1e-9 * max(1.0, float(np.max(np.abs(p)))) if p.size else 0.0
        bad = np.abs(p) >= 1.0 - tol if self.sys.isdtime() else p.real >= -tol
        return p[bad]

    @property
    def stable(self):
        """Whether every closed-loop pole is asymptotically stable (see :attr:`unstable_poles`)."""
        return self.unstable_poles.size == 0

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
    with single_threaded():
        K, method = _place_gain(sys, poles, method)
        return StateFeedback(
            K, reference_gain(sys, K), _sorted(np.linalg.eigvals(sys.A - sys.B @ K[None])),
            method, sys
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


# --- the plant at the loop rate --------------------------------------------------------------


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
