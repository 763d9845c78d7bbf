# estimates.py - fit results: estimates with standard errors and confidence intervals
"""Estimates with standard errors and Student-t intervals, fit results, and the true values."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .runlog import RunLog


@dataclass(frozen=True)
class Estimate:
    """One fitted parameter.

    Attributes
    ----------
    name : str
    value : float
        The least-squares estimate (in ``unit``).
    std_error : float
        Its standard error from the Jacobian (in ``unit``).
    ci_low, ci_high : float
        The confidence interval (in ``unit``).
    level : float
        Confidence level of the interval (e.g. 0.95).
    unit : str
    """

    name: str
    value: float
    std_error: float
    ci_low: float
    ci_high: float
    level: float
    unit: str

    def contains(self, value):
        """Whether ``value`` lies inside the confidence interval."""
        return bool(self.ci_low <= float(value) <= self.ci_high)

    @property
    def half_width(self):
        """Half the interval's width (in ``unit``)."""
        return 0.5 * (self.ci_high - self.ci_low)

    def __str__(self):
        return (f"{self.name} = {self.value:.5g} ± {self.half_width:.2g} {self.unit} "
                f"({self.level:.0%} CI [{self.ci_low:.5g}, {self.ci_high:.5g}])")


@dataclass(frozen=True)
class FitResult:
    """The result of a least-squares identification.

    Attributes
    ----------
    estimates : dict of str -> Estimate
        The physical parameters (``tau`` and ``gain``, or ``rolling_gain``).
    nuisance : dict of str -> float
        Fitted initial conditions.
    covariance : numpy.ndarray
        Covariance of all fitted quantities, in the order of ``names``.
    names : tuple of str
    noise : dict of str -> float
        Residual standard deviation per channel (rad for ``angle``, m for ``position``).
    n_samples : int
        Number of residuals.
    dof : int
        Degrees of freedom (residuals minus parameters).
    predicted : dict of str -> numpy.ndarray
        The fitted model's θ (and x) at the sample times.
    success : bool
        Whether the optimizer converged.
    """

    estimates: dict
    nuisance: dict
    covariance: np.ndarray = field(repr=False)
    names: tuple
    noise: dict
    n_samples: int
    dof: int
    predicted: dict = field(repr=False)
    success: bool

    def __getitem__(self, name):
        return self.estimates[name]

    @property
    def motor_pole(self):
        """p = 1/τ (1/s)."""
        return 1.0 / self.estimates["tau"].value

    @property
    def input_gain(self):
        """b = K_m/τ (rad/s² per V)."""
        return self.estimates["gain"].value / self.estimates["tau"].value

    def table(self, digits=5):
        """The estimates as fixed-precision lines, one per parameter (deterministic text)."""
        lines = []
        for e in self.estimates.values():
            lines.append(f"{e.name:<13} {e.value:.{digits}g} {e.unit}  ±{e.half_width:.2g}  "
                         f"[{e.ci_low:.{digits}g}, {e.ci_high:.{digits}g}] ({e.level:.0%} CI)")
        return "\n".join(lines)


#: (name, unit) of the physical parameters.
_UNITS = {"tau": "s", "gain": "rad/s/V", "rolling_gain": "m/s^2/rad"}


def _estimates(names, x, cov, dof, level, physical):
    from scipy import stats  # here: scipy.stats takes about a second to import

    q = float(stats.t.ppf(0.5 * (1.0 + level), dof))
    out = {}
    for i, name in enumerate(names):
        if name in physical:
            se = float(math.sqrt(max(cov[i, i], 0.0)))
            out[name] = Estimate(name, float(x[i]), se, float(x[i] - q * se), float(x[i] + q * se),
                                 float(level), _UNITS[name])
    return out


def _covariance(res, n_params):
    J = res.jac
    dof = res.fun.size - n_params
    s2 = float(2.0 * res.cost / dof)
    # pseudo-inverse through the SVD: robust when a nuisance direction is weak
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    tol = np.finfo(float).eps * max(J.shape) * sv[0]
    sv = sv[sv > tol]
    vt = vt[: sv.size]
    return (vt.T / sv**2) @ vt * s2, dof


def _check_log(log):
    if not isinstance(log, RunLog):
        raise TypeError(f"log must be a bblab.identify.RunLog, got {type(log).__name__}")
    return log


def _check_level(level):
    if not (0.0 < level < 1.0):
        raise ValueError(f"level = {level!r} is out of range; allowed: 0 < level < 1")



def true_values(params=None, variant="published"):
    """τ, K_m and a that :mod:`bblab.model` implies for a parameter set: what a fit should find.

    Parameters
    ----------
    params : Params or str, optional
        Default ``"published"``.
    variant : {"published", "corrected"}

    Returns
    -------
    dict
        ``tau_s`` (s), ``gain_rad_per_s_per_V`` (rad/s per V), ``rolling_gain`` (m/s² per rad).

    Examples
    --------
    >>> v = true_values()
    >>> round(v["tau_s"] * 1e3, 3), round(v["gain_rad_per_s_per_V"], 2), round(v["rolling_gain"], 4)
    (8.617, 30.12, 1.7748)
    """
    from .. import model

    c = model.coefficients(params, variant)
    return {"tau_s": 1.0 / c.motor_pole, "gain_rad_per_s_per_V": c.input_gain / c.motor_pole,
            "rolling_gain": c.rolling_gain}
