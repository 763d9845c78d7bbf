# models.py - numeric ball-and-beam models: linear state space, transfer function, nonlinear rhs
"""Numeric models of the ball, beam and motor.

Two variants:

``published`` (default)
    Eq. 7 of the report as published: the motor-shaft angle is used as the beam
    angle (no gearbox), and the rolling gain is m·g/(m + J/l²) with J taken about
    the contact point (so the parallel-axis term is counted twice).  Eq. 7 prints
    B = 3.4953×10⁻³; the value that gives its own transfer-function gain 6207 and
    the report's K is 3495.3, which is what this variant uses (see :func:`eq7_printed`).

``corrected``
    Both errata fixed: θ is the beam angle, so B is divided by the gear ratio N,
    and the rolling gain uses the inertia about the spool centre,
    m·g/(m + J_c/l²) = m·g·l²/J.  Each correction can be switched on its own with
    ``gearbox=`` and ``parallel_axis=``.

The nonlinear plant (from the Lagrange derivation in :mod:`bblab.model.derive`) is::

    ẍ = a·sin θ + c·x·θ̇²
    θ̈ = −p·θ̇ + b·V − λ·x·cos θ          (λ ≠ 0 only with load=True)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from . import params as _params

__all__ = [
    "STATE_NAMES",
    "VARIANTS",
    "Coefficients",
    "coefficients",
    "linear",
    "matrices",
    "transfer_function",
    "nonlinear_rhs",
    "eq7_printed",
]

#: State names, in order, with units m, m/s, rad, rad/s.
STATE_NAMES = ("x", "x_dot", "theta", "theta_dot")
#: The model variants.
VARIANTS = ("published", "corrected")


@dataclass(frozen=True)
class Coefficients:
    """Coefficients of the plant, SI units.

    Attributes
    ----------
    rolling_gain : float
        a, spool acceleration per unit sin θ (m/s² per rad at small angles).
    centripetal : float
        c, the x·θ̇² coefficient (dimensionless).
    motor_pole : float
        p = K_t²/(J_sys R) (1/s).
    input_gain : float
        b, angular acceleration per volt (rad/s² per V).
    load_gain : float
        λ, angular deceleration per metre of spool offset from its weight (rad/s² per m).
    gear_ratio : float
        N.
    variant : str
    gearbox : bool
        Whether θ is the beam angle (B divided by N).
    parallel_axis : bool
        Whether the rolling gain uses the centre inertia.
    """

    rolling_gain: float
    centripetal: float
    motor_pole: float
    input_gain: float
    load_gain: float
    gear_ratio: float
    variant: str
    gearbox: bool
    parallel_axis: bool

    def to_dict(self):
        return asdict(self)


def _resolve(variant, gearbox, parallel_axis):
    if variant not in VARIANTS:
        raise ValueError(f"variant = {variant!r} is not allowed; allowed: {list(VARIANTS)}")
    default = variant == "corrected"
    return (default if gearbox is None else bool(gearbox),
            default if parallel_axis is None else bool(parallel_axis))


def coefficients(params=None, variant="published", *, gearbox=None, parallel_axis=None, load=False):
    """Plant coefficients for a parameter set and variant.

    Parameters
    ----------
    params : Params or str or dict, optional
        Parameter set (default: the report's, ``"published"``).
    variant : {"published", "corrected"}
        Which model.
    gearbox : bool, optional
        Apply the gearbox correction (θ is the beam angle, B/N). Default: on for
        ``corrected``, off for ``published``.
    parallel_axis : bool, optional
        Use the centre inertia in the rolling gain. Default as ``gearbox``.
    load : bool
        Include the spool's weight as a load torque through the gearbox.

    Returns
    -------
    Coefficients

    Raises
    ------
    ValueError
        Unknown variant, or (parallel-axis correction) a contact-point inertia not above m·l².

    Examples
    --------
    >>> c = coefficients()
    >>> round(c.rolling_gain, 4), round(c.motor_pole, 2), round(c.input_gain, 1)
    (1.7748, 116.04, 3495.3)
    >>> round(coefficients(variant="corrected").rolling_gain, 3)
    2.167
    """
    p = _params.load("published" if params is None else params)
    gearbox, parallel_axis = _resolve(variant, gearbox, parallel_axis)
    s, m = p.spool, p.motor
    if parallel_axis:
        s.check_contact_inertia()
        eff_mass = s.mass + s.centre_inertia / s.rolling_radius**2  # = J/l²
    else:
        eff_mass = s.mass + s.inertia / s.rolling_radius**2          # as Eq. 1 (double count)
    a = s.mass * p.gravity / eff_mass
    c = s.mass / eff_mass
    pole = m.torque_constant**2 / (m.system_inertia * m.resistance)
    b = m.torque_constant / (m.system_inertia * m.resistance)
    n = m.gear_ratio
    lam = s.mass * p.gravity / (n * m.system_inertia) if load else 0.0
    if gearbox:
        b /= n
        lam /= n
    return Coefficients(a, c, pole, b, lam, n, variant, gearbox, parallel_axis)


def linear(params=None, variant="published", *, gearbox=None, parallel_axis=None):
    """The linear 4-state model as a ``control.StateSpace`` (Eq. 6/7).

    Parameters
    ----------
    params, variant, gearbox, parallel_axis
        As :func:`coefficients`.

    Returns
    -------
    control.StateSpace
        States ``x, x_dot, theta, theta_dot`` (m, m/s, rad, rad/s), input ``V`` (volts),
        output ``x`` (m).

    Examples
    --------
    >>> sys = linear()
    >>> [round(float(v), 4) for v in (sys.A[1, 2], sys.A[3, 3], sys.B[3, 0])]
    [1.7748, -116.0436, 3495.2887]
    >>> sys.state_labels
    ['x', 'x_dot', 'theta', 'theta_dot']
    """
    import control  # here, not at import: the coefficients and the matrices need only numpy

    A, B, C, D = matrices(params, variant, gearbox=gearbox, parallel_axis=parallel_axis)
    return control.ss(A, B, C, D, states=list(STATE_NAMES), inputs=["V"], outputs=["x"],
                      name=f"ballbeam_{variant}")


def matrices(params=None, variant="published", *, gearbox=None, parallel_axis=None):
    """The matrices A, B, C, D of :func:`linear` as numpy arrays (no python-control needed).

    Parameters
    ----------
    params, variant, gearbox, parallel_axis
        As :func:`coefficients`.

    Returns
    -------
    A, B, C, D : numpy.ndarray
        Shapes (4, 4), (4, 1), (1, 4), (1, 1); states ``x, x_dot, theta, theta_dot``
        (m, m/s, rad, rad/s), input V (volts), output x (m).

    Examples
    --------
    >>> A, B, C, D = matrices()
    >>> [round(float(v), 4) for v in (A[1, 2], A[3, 3], B[3, 0])]
    [1.7748, -116.0436, 3495.2887]
    """
    c = coefficients(params, variant, gearbox=gearbox, parallel_axis=parallel_axis)
    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [0.0, 0.0, c.rolling_gain, 0.0],
                  [0.0, 0.0, 0.0, 1.0],
                  [0.0, 0.0, 0.0, -c.motor_pole]])
    B = np.array([[0.0], [0.0], [0.0], [c.input_gain]])
    C = np.array([[1.0, 0.0, 0.0, 0.0]])
    return A, B, C, np.array([[0.0]])


def transfer_function(params=None, variant="published", *, gearbox=None, parallel_axis=None):
    """X(s)/V(s) = a·b / (s³ (s + p)) as a ``control.TransferFunction`` (Eq. 5/7).

    Examples
    --------
    >>> G = transfer_function()
    >>> round(float(G.num[0][0][-1]), 1), [round(float(v), 2) for v in G.den[0][0]]
    (6203.6, [1.0, 116.04, 0.0, 0.0, 0.0])
    """
    import control

    c = coefficients(params, variant, gearbox=gearbox, parallel_axis=parallel_axis)
    return control.tf([c.rolling_gain * c.input_gain], [1.0, c.motor_pole, 0.0, 0.0, 0.0],
                      inputs=["V"], outputs=["x"])


def nonlinear_rhs(params=None, variant="published", *, gearbox=None, parallel_axis=None, load=False):
    """The nonlinear right-hand side f(x, u) = dx/dt.

    Parameters
    ----------
    params, variant, gearbox, parallel_axis, load
        As :func:`coefficients`.

    Returns
    -------
    callable
        ``f(x, u)``: x has shape (4,) or (4, n) (SI units), u volts (scalar or (n,));
        returns dx/dt with the shape of x.  ``f.coefficients`` holds the coefficients.

    Examples
    --------
    >>> f = nonlinear_rhs()
    >>> [round(float(v), 4) for v in f([0.0, 0.0, 0.1, 0.0], 0.0)]
    [0.0, 0.1772, 0.0, 0.0]
    """
    c = coefficients(params, variant, gearbox=gearbox, parallel_axis=parallel_axis, load=load)
    a, cc, pole, b, lam = c.rolling_gain, c.centripetal, c.motor_pole, c.input_gain, c.load_gain

    def f(x, u):
        x = np.asarray(x, dtype=float)
        pos, vel, th, om = x[0], x[1], x[2], x[3]
        acc = a * np.sin(th) + cc * pos * om * om
        alpha = -pole * om + b * np.asarray(u, dtype=float) - lam * pos * np.cos(th)
        return np.stack([vel, acc, om, alpha * np.ones_like(om)])

    f.coefficients = c
    return f


def eq7_printed():
    """Eq. 7's A and B exactly as printed in the report (with the B typo ×10⁻³).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)

    Examples
    --------
    >>> A, B = eq7_printed()
    >>> float(B[3, 0])
    0.0034953
    """
    A = np.array([[0, 1, 0, 0], [0, 0, 1.7758, 0], [0, 0, 0, 1], [0, 0, 0, -116.0426]], dtype=float)
    B = np.array([[0.0], [0.0], [0.0], [3.4953e-3]])
    return A, B
