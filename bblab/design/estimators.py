# estimators.py - state estimators: Luenberger observer, steady-state Kalman filter, discrete current estimator
"""State estimators for the ball and beam (the report's future work, §V).

The rig measures the spool position (PING) and the beam angle (tilt sensor); the report
differentiated both to get the velocities. An observer estimates them instead:

* :func:`luenberger`: continuous observer by pole placement on the dual system;
* :func:`kalman`: steady-state Kalman filter (``control.lqe``), process noise on the input;
* :func:`discrete_observer`: a current estimator at the loop rate, used by
  :func:`bblab.design.sampled.sampled_loop` and :func:`bblab.simulate.simulate`
  (``velocity="observer"``);
* :func:`discrete_kalman`: the steady-state Kalman filter in the same current form
  (``control.dlqe``).

The two discrete ones are what the firmware runs (protocol v1.2 ``EST OBS``): its ``sys.A``,
``sys.B`` and ``L`` go to the rig with :meth:`bblab.rig.Rig.set_observer`.

All of them are also reachable as ``bblab.design.<name>``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np

from .placement import _sorted, _sys, check_poles, discretize, observability

__all__ = ["MEASURED_OUTPUTS", "Observer", "discrete_kalman", "discrete_observer", "kalman",
           "luenberger"]

#: The rig measures spool position (PING) and beam angle (tilt sensor): rows of C.
MEASURED_OUTPUTS = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class Observer:
    """A state estimator x̂' = A x̂ + B u + L (y − C x̂) (or its discrete form).

    Attributes
    ----------
    L : numpy.ndarray, shape (n, p)
        Observer gain.
    C : numpy.ndarray, shape (p, n)
        The measured outputs.
    poles : numpy.ndarray
        Estimator poles: eig(A − LC), or for the discrete current estimator eig(A − L C A).
    kind : str
        ``"luenberger"``, ``"kalman"`` or ``"discrete"``.
    sys : control.StateSpace
        The model it runs on.
    P : numpy.ndarray or None
        Steady-state error covariance (Kalman).
    """

    L: np.ndarray
    C: np.ndarray
    poles: np.ndarray
    kind: str
    sys: control.StateSpace = field(repr=False)
    P: np.ndarray | None = field(default=None, repr=False)

    def system(self):
        """The continuous observer as a system: inputs [u, y...], outputs x̂.

        Returns
        -------
        control.StateSpace
        """
        A, B = self.sys.A, self.sys.B
        n = A.shape[0]
        return control.ss(
            A - self.L @ self.C,
            np.hstack([B, self.L]),
            np.eye(n),
            np.zeros((n, B.shape[1] + self.C.shape[0])),
            self.sys.dt,
        )


def _measured(C):
    return MEASURED_OUTPUTS.copy() if C is None else np.atleast_2d(np.asarray(C, dtype=float))


def luenberger(sys, poles, C=None):
    """A Luenberger observer by pole placement on the dual, L = place(Aᵀ, Cᵀ, poles)ᵀ.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous plant.
    poles : sequence of complex
        n observer poles (typically 3–5× faster than the controller's).
    C : array_like, optional
        Measured outputs (default :data:`MEASURED_OUTPUTS`, x and θ as on the rig).

    Returns
    -------
    Observer

    Raises
    ------
    ValueError
        Bad pole set, or (A, C) not observable.

    Examples
    --------
    >>> from bblab import model
    >>> o = luenberger(model.linear(), [-30, -31, -32, -33])
    >>> np.round(np.sort(o.poles.real), 3).tolist()
    [-33.0, -32.0, -31.0, -30.0]
    """
    sys = _sys(sys)
    C = _measured(C)
    p = check_poles(poles, sys.nstates)
    if not observability(sys, C).full:
        raise ValueError("(A, C) is not observable; the observer poles cannot be placed")
    L = np.asarray(control.place(sys.A.T, C.T, p), dtype=float).T
    return Observer(L, C, _sorted(np.linalg.eigvals(sys.A - L @ C)), "luenberger", sys)


def kalman(sys, process_noise, measurement_noise, C=None):
    """A steady-state Kalman filter (``control.lqe``) with process noise on the input.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous plant; the process noise enters through B (a voltage disturbance).
    process_noise : float
        Input-disturbance intensity (V² s).
    measurement_noise : sequence of float
        Measurement noise variance of each output (m², rad²).
    C : array_like, optional
        Measured outputs (default :data:`MEASURED_OUTPUTS`).

    Returns
    -------
    Observer
        ``kind="kalman"``, with the steady-state covariance ``P``.

    Raises
    ------
    ValueError
        A non-positive noise level.

    Examples
    --------
    >>> from bblab import model
    >>> o = kalman(model.linear(), 0.1, [1e-6, 1e-5])
    >>> bool(np.all(o.poles.real < 0))
    True
    """
    sys = _sys(sys)
    C = _measured(C)
    qn = float(process_noise)
    rn = np.atleast_1d(np.asarray(measurement_noise, dtype=float))
    if not (qn > 0 and np.isfinite(qn)):
        raise ValueError(
            f"process_noise = {process_noise!r} is out of range; allowed: finite and > 0 (V^2 s)"
        )
    if rn.size != C.shape[0] or not np.all(rn > 0):
        raise ValueError(
            f"measurement_noise = {rn.tolist()} is out of range; allowed: {C.shape[0]} "
            "finite values > 0"
        )
    L, P, E = control.lqe(sys.A, sys.B, C, [[qn]], np.diag(rn))
    return Observer(np.asarray(L, dtype=float), C, _sorted(E), "kalman", sys, np.asarray(P))


def discrete_observer(sys, rate_hz, poles, C=None):
    """A discrete *current* estimator at the loop rate (Franklin, Powell & Workman).

    Predict x̄ₖ₊₁ = Φ x̂ₖ + Γ uₖ, correct x̂ₖ = x̄ₖ + L (yₖ − C x̄ₖ); the estimation error
    evolves with Φ − L C Φ, whose eigenvalues are ``poles`` (given in z).

    Parameters
    ----------
    sys : control.StateSpace
        Continuous plant.
    rate_hz : float
        Loop rate (Hz).
    poles : sequence of complex
        n estimator poles in z (|z| < 1), or in s if all have negative real part and
        ``|z|`` would be ambiguous: pass ``numpy.exp(s / rate_hz)`` yourself to be explicit.
    C : array_like, optional
        Measured outputs (default :data:`MEASURED_OUTPUTS`).

    Returns
    -------
    Observer
        ``kind="discrete"``; ``sys`` is the ZOH plant.

    Examples
    --------
    >>> from bblab import model
    >>> o = discrete_observer(model.linear(), 100, np.exp(np.array([-30, -31, -32, -33]) / 100))
    >>> bool(np.all(np.abs(o.poles) < 1))
    True
    """
    sysd = discretize(sys, rate_hz)
    C = _measured(C)
    p = check_poles(poles, sysd.nstates)
    Phi = sysd.A
    L = np.asarray(control.place(Phi.T, (C @ Phi).T, p), dtype=float).T
    return Observer(L, C, _sorted(np.linalg.eigvals(Phi - L @ C @ Phi)), "discrete", sysd)


def discrete_kalman(sys, rate_hz, process_noise, measurement_noise, C=None):
    """The steady-state Kalman filter at the loop rate, as a *current* estimator.

    ``control.dlqe`` on the ZOH plant, with the process noise entering through Γ (a voltage
    disturbance held over each period), gives the prior covariance P; the current-form gain
    is L = P Cᵀ (C P Cᵀ + R)⁻¹ (the predictor-form gain ``dlqe`` returns is Φ L). Same form
    and conventions as :func:`discrete_observer`, so the firmware runs either.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous plant.
    rate_hz : float
        Loop rate (Hz).
    process_noise : float
        Variance of the input disturbance per period (V²).
    measurement_noise : sequence of float
        Measurement noise variance of each output (m², rad²), e.g. the PING's (0.2 mm)².
    C : array_like, optional
        Measured outputs (default :data:`MEASURED_OUTPUTS`).

    Returns
    -------
    Observer
        ``kind="discrete"``; ``sys`` is the ZOH plant, ``P`` the prior covariance.

    Raises
    ------
    ValueError
        A non-positive noise level.

    Examples
    --------
    >>> from bblab import model
    >>> o = discrete_kalman(model.linear(), 100, 0.01, [(0.2e-3) ** 2, (0.5e-3) ** 2])
    >>> o.kind, bool(np.all(np.abs(o.poles) < 1))
    ('discrete', True)
    """
    sysd = discretize(sys, rate_hz)
    C = _measured(C)
    qn = float(process_noise)
    rn = np.atleast_1d(np.asarray(measurement_noise, dtype=float))
    if not (qn > 0 and np.isfinite(qn)):
        raise ValueError(
            f"process_noise = {process_noise!r} is out of range; allowed: finite and > 0 (V^2)"
        )
    if rn.size != C.shape[0] or not np.all((rn > 0) & np.isfinite(rn)):
        raise ValueError(
            f"measurement_noise = {rn.tolist()} is out of range; allowed: {C.shape[0]} "
            "finite values > 0"
        )
    Phi, Gam = sysd.A, sysd.B
    R = np.diag(rn)
    _, P, _ = control.dlqe(Phi, Gam, C, [[qn]], R)
    P = np.asarray(P, dtype=float)
    L = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    poles = _sorted(np.linalg.eigvals(Phi - L @ C @ Phi))
    return Observer(L, C, poles, "discrete", sysd, P)
