# teach - what the notebooks show and check: plots, tuning, step specs, robustness, checks
"""The teaching layer, on top of model, design, simulation and identification.

* :mod:`bblab.teach.plots`: drawings with units (the rig, responses, fits, pole maps).
* :mod:`bblab.teach.animation`: a run or a rig log replayed, the beam tilting and the spool
  rolling (``bblab.plots.animate``), stored as :mod:`bblab.teach.player`'s reproducible
  JavaScript player.
* :mod:`bblab.teach.tuning`: gain tuning; built on :mod:`bblab.teach.stepspecs`
  (the report's specs, verdicts, spec bands) and :mod:`bblab.teach.robustness`
  (robustness maps, assessing a design under parameter spread); its ipywidgets tuner is
  :mod:`bblab.teach.tuner`.
* :mod:`bblab.teach.classical`: the classical route of notebook 04 (an inner angle loop, a lead
  compensator and a prefilter on the position).
* :mod:`bblab.teach.score`: a design scored on what it does, with partial credit per spec
  (simulated on the realistic loop, or from a rig log), and a class table.
* :mod:`bblab.teach.check`: the notebooks' exercise checks, one submodule per topic.

Submodules load on first use (``from bblab.teach import plots``); the short names
``bblab.plots``, ``bblab.tuning``, ``bblab.check`` ... are the same modules.
"""

from __future__ import annotations

import importlib

__all__ = ["animation", "check", "classical", "player", "plots", "robustness", "score",
           "stepspecs", "tuner", "tuning"]


def __getattr__(name):
    if name in __all__:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
