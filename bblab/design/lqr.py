# lqr.py - optimal state feedback: Bryson's rule, LQR, discrete LQR, and how close an LQR gets to a K
"""Optimal state feedback for the ball and beam (the report's "LQR came very close", and past it).

* :func:`bryson_weights`, :data:`BRYSON_DEFAULT`: Q and R from the largest acceptable
  excursion of each state and of the control.
* :func:`lqr_bryson`: ``control.lqr`` with Bryson's weights; :func:`dlqr_bryson`: the same
  with ``control.dlqr`` on the ZOH plant at the loop rate. Both return a
  :class:`bblab.design.placement.StateFeedback`.
* :func:`return_difference`: Kalman's inverse-optimality test. For the report's K the
  minimum of |1 + K(jωI − A)⁻¹B| is about 0.66 < 1, so no LQR reproduces it exactly.
* :func:`closest_lqr`: the diagonal-Q LQR whose gain comes closest to a given K.

All of them are reachable as ``bblab.design.<name>``.
"""

from __future__ import annotations

import control
import numpy as np

from .placement import StateFeedback, _sorted, _sys, discretize, reference_gain

__all__ = [
    "BRYSON_DEFAULT",
    "bryson_weights",
    "closest_lqr",
    "dlqr_bryson",
    "lqr_bryson",
    "return_difference",
]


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
    # K (jωI − A)⁻¹ B at every ω in one batched solve: the same numbers as evaluating
    # control.ss(A, B, K, 0) at 1j·w (equal to the last bit, tested), 20x faster than its
    # loop over the frequencies
    A, B = np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float)
    n = A.shape[0]
    M = (1j * w)[:, None, None] * np.eye(n) - A
    L = (K @ np.linalg.solve(M, np.broadcast_to(B, (w.size, n, 1)))).reshape(-1)
    mag = np.abs(1.0 + L)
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
