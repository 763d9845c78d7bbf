# design - controller and estimator design: the one place to import them from
"""Controller and estimator design for the ball and beam (report §III, and past it).

Everything LTI goes through python-control (``ctrb``, ``obsv``, ``place``, ``acker``,
``lqr``, ``lqe``, ``c2d``, ``dlqr``); the modules below add the checks, the report's
reasoning and result objects, and this module gathers them, so that
``from bblab import design`` and ``design.place(...)`` reach every design:

* :mod:`bblab.design.placement`: :func:`controllability`, :func:`observability`,
  :func:`check_poles`, :func:`reference_gain` (Nbar = −1/(C(A−BK)⁻¹B)), :func:`place`
  (``control.place``, ``control.acker`` for repeated poles) returning a
  :class:`StateFeedback` with K, Nbar and its step, and :func:`discretize`.
* :mod:`bblab.design.pole_specs`: :func:`specs_to_poles`, ζ from %OS and ω_n from a 2 % settling
  time. The report's 4.33 % and 0.8 s give −5 ± 5j; :func:`spec_check` shows that with the
  extra poles at −20 and −60 the full loop then settles in 0.911 s, which is why it moved
  to −6 ± 6j (0.769 s).
* :mod:`bblab.design.lqr`: :func:`bryson_weights`, :func:`lqr_bryson`, :func:`dlqr_bryson` (LQR
  with Bryson's rule, continuous and at the loop rate), :func:`return_difference` and
  :func:`closest_lqr`.
* :mod:`bblab.design.integral`: :func:`place_integral`, integral action through an augmented
  state.
* :mod:`bblab.design.estimators`: :func:`luenberger`, :func:`kalman`, :func:`discrete_observer`,
  :func:`discrete_kalman`: a Luenberger observer, a steady-state Kalman filter (the report's
  future work), and a current estimator at the loop rate by poles or by noise levels, which
  the firmware runs (protocol v1.2, :meth:`bblab.rig.Rig.set_observer`).
* :mod:`bblab.design.sampled`: :func:`sampled_loop`, the closed loop at the sample rate (ZOH
  plant, true-state or filtered-difference velocities, optional one-sample delay, observer
  or integral), with its spectral radius: 1.056 at 10 Hz and 0.941 at 100 Hz for the
  report's K.

Examples
--------
>>> from bblab import design, model
>>> [round(float(k), 4) for k in design.place(model.linear(), [-6+6j, -6-6j, -20, -60]).K]
[13.9274, 3.2497, 0.6386, -0.0069]
"""

from __future__ import annotations

from .estimators import (
    MEASURED_OUTPUTS,
    Observer,
    discrete_kalman,
    discrete_observer,
    kalman,
    luenberger,
)
from .integral import IntegralFeedback, integral_augment, place_integral
from .lqr import (
    BRYSON_DEFAULT,
    bryson_weights,
    closest_lqr,
    dlqr_bryson,
    lqr_bryson,
    return_difference,
)
from .placement import (
    ClosedLoopStep,
    RankCheck,
    StateFeedback,
    check_poles,
    controllability,
    discretize,
    observability,
    place,
    reference_gain,
)
from .pole_specs import DominantPoles, spec_check, specs_to_poles
from .sampled import SampledLoop, sampled_loop

__all__ = [
    "BRYSON_DEFAULT",
    "MEASURED_OUTPUTS",
    "ClosedLoopStep",
    "DominantPoles",
    "IntegralFeedback",
    "Observer",
    "RankCheck",
    "SampledLoop",
    "StateFeedback",
    "bryson_weights",
    "check_poles",
    "closest_lqr",
    "controllability",
    "discrete_observer",
    "discrete_kalman",
    "discretize",
    "dlqr_bryson",
    "integral_augment",
    "kalman",
    "lqr_bryson",
    "luenberger",
    "observability",
    "place",
    "place_integral",
    "reference_gain",
    "return_difference",
    "sampled_loop",
    "spec_check",
    "specs_to_poles",
]
