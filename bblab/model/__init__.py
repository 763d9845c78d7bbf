# model - parameters, the sympy derivation, and the numeric models (report Eq. 1-7)
"""The model layer: parameter sets, the symbolic derivation and the numeric models.

* :mod:`bblab.model.params`: parameter sets as data (``bblab/data/params/*.json``),
  validation naming field, value and range, the App. 3 formulas, datasheet conversions.
* :mod:`bblab.model.derive`: sympy: Newton–Euler (App. 1), Lagrange on a rotating beam,
  the DC motor (App. 2), the combined model. Imported on first use (sympy is slow to import).
* :mod:`bblab.model.models`: :func:`linear` (``control.StateSpace``), :func:`matrices` (its
  A, B, C, D as numpy arrays), :func:`transfer_function`, :func:`coefficients`, :func:`nonlinear_rhs`, :func:`eq7_printed`;
  variants ``published`` (default, Eq. 7 as printed but for the B typo) and ``corrected``.
  Its names are re-exported here: ``bblab.model.linear()``.
* :mod:`bblab.model.variants`: every student their own plant, a seeded variant of the
  parameters from a keyed hash of the student id; :mod:`bblab.model.active`: the active
  plant, which :func:`use_variant` sets (the default of :func:`bblab.model.params.load`, so
  of everything above).

Examples
--------
>>> from bblab import model
>>> round(float(model.linear().A[1, 2]), 4)
1.7748
"""

from __future__ import annotations

import importlib

from . import active, params, variants
from .active import use_variant
from .models import (
    STATE_NAMES,
    VARIANTS,
    Coefficients,
    coefficients,
    eq7_printed,
    linear,
    matrices,
    nonlinear_rhs,
    transfer_function,
)

__all__ = [
    "STATE_NAMES",
    "VARIANTS",
    "Coefficients",
    "active",
    "coefficients",
    "derive",
    "eq7_printed",
    "linear",
    "matrices",
    "models",
    "nonlinear_rhs",
    "params",
    "transfer_function",
    "use_variant",
    "variants",
]


def __getattr__(name):
    if name == "derive":
        return importlib.import_module(".derive", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
