# simulate - the Simulink-equivalent sampled-data simulator and what it is built of
"""The simulation layer: the report's Simulink diagram, and past it.

* :mod:`bblab.simulate.loop`: :func:`simulate`, one sampled-data closed-loop run
  (controller at f_s, zero-order hold, the plant in continuous time between samples).
* :mod:`bblab.simulate.plant`: :class:`Plant` and :func:`plant_coefficients` (the continuous
  plant, exact ZOH for the linear one, RK4 substeps for the nonlinear one, friction,
  backlash, the beam's ends).
* :mod:`bblab.simulate.engine`: :func:`run_loop`, the vectorised loop behind both
  :func:`simulate` and :mod:`bblab.simulate.batch`.
* :mod:`bblab.simulate.blocks`: saturation, PWM, deadzone, filters, friction, backlash and
  the firmware controller port; :mod:`bblab.simulate.sensors`: the tilt ADC and the PING.
* :mod:`bblab.simulate.disturb`: disturbances and faults as data (a kick, a push, PING
  dropout and noise bursts, tilt drift, a motor deadband), ``simulate(..., disturb=...)``; the
  same spec drives the simulated rig and firmware in the loop.
* :mod:`bblab.simulate.result`: :class:`SimResult`.
* :mod:`bblab.simulate.batch`: vectorised Monte Carlo; :mod:`bblab.simulate.fit`: the
  friction/deadzone/backlash fit to the report's Fig. 8.

:func:`step_metrics` / :class:`StepMetrics` (from :mod:`bblab.core.metrics`) are
re-exported here for the rig and its client.

Examples
--------
>>> from bblab import simulate
>>> res = simulate.simulate([13.9198, 3.2479, 0.6386, -0.0069])
>>> round(res.metrics.overshoot_pct, 1)
3.4
"""

from __future__ import annotations

from ..core.metrics import StepMetrics, step_metrics
from .engine import run_loop
from .loop import simulate
from .plant import Plant, plant_coefficients
from .result import SimResult

__all__ = [
    "Plant",
    "SimResult",
    "StepMetrics",
    "plant_coefficients",
    "run_loop",
    "simulate",
    "step_metrics",
]
