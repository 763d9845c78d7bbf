# check - exercise checks for the notebooks: one deterministic verdict line per check
"""Exercise checks for the notebook series.

Each check compares a student's answer with the reference numerically (with a
tolerance) and prints one deterministic line, ``✓ <what>`` or ``✗ <specific hint>``;
the machinery is in :mod:`bblab.teach.check.core`. Points come from the graded cell's
metadata, not from the check.

Checks are grouped by topic, one submodule per topic, e.g.
``bblab.teach.check.derivation`` (notebooks 01–02), ``bblab.teach.check.identification`` (03),
``bblab.teach.check.design`` (04–05).

**Adding a topic.** Drop a new module ``bblab/teach/check/<topic>.py`` into this folder (build
its checks from :mod:`bblab.teach.check.core`); it is found automatically below and is
reachable as ``bblab.teach.check.<topic>`` (imported on first use). There is no list to edit in
this file.

Examples
--------
>>> from bblab import check
>>> _ = check.core.number(0.0332, 0.033189, "K_t", rtol=1e-3)
✓ K_t
"""

from __future__ import annotations

import importlib
import pkgutil

from . import core
from .core import FAIL, PASS, Verdict, verdict

__all__ = ["FAIL", "PASS", "TOPICS", "Verdict", "core", "verdict"]


def _topic_names():
    return tuple(sorted(info.name for info in pkgutil.iter_modules(__path__)
                        if not info.name.startswith("_") and info.name != "core"))


#: The topic submodules found in this package (sorted by name). Each is imported on first use
#: (``check.derivation`` imports sympy: a notebook that does not check a derivation does not
#: pay for it).
TOPICS = _topic_names()
__all__ += list(TOPICS)


def __getattr__(name):
    if name in TOPICS:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
