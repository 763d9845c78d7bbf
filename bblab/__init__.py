# bblab - the ball-and-beam control lab
"""bblab: a Jupyter course lab for the ball-and-beam experiment of Trapp & Selby (MIT).

Layers (data flows one way)::

    params -> derive (sympy) -> model -> design / simulate -> rig, plots, tuning, check -> cli

Import the modules you need, e.g. ``from bblab import params, model``.
"""

from . import derive, model, params
from .diagnostics import diagnose

__all__ = ["params", "derive", "model", "diagnose", "__version__"]
__version__ = "0.1.0"
