# cli/model.py - `bblab model`: print the linear model as JSON
"""``bblab model [--variant published|corrected] [--params FILE] --json``.

The JSON is strict: a parameter set whose model leaves the floating-point range (e.g. a
mass of 1e308 kg) is refused, naming the first entry that is not finite, instead of
printing ``Infinity``.
"""

from __future__ import annotations

import numpy as np

from .. import model
from ..model import params
from . import json_text

__all__ = ["finite_linear", "register", "run", "model_json"]


def register(sub):
    p = sub.add_parser("model", help="print the linear model (Eq. 7) in SI units")
    p.add_argument("--variant", choices=model.VARIANTS, default="published")
    p.add_argument("--params", metavar="FILE", default="published",
                   help="parameter set name or JSON file in SI units (default: published)")
    p.add_argument("--json", action="store_true", help="print JSON (the only format for now)")
    p.set_defaults(func=run)


def _finite(params_set, A, B):
    for name, M in (("A", A), ("B", B)):
        bad = np.argwhere(~np.isfinite(M))
        if bad.size:
            i, j = bad[0]
            raise ValueError(
                f"{name}[{i}][{j}] = {float(M[i, j])!r} is not finite (the parameter set "
                f"{params_set.name!r} is out of floating-point range); allowed: parameter "
                "values that give a finite model"
            )


def finite_linear(params_set, variant):
    """``model.linear(params_set, variant)``, refused when an entry is not finite.

    Raises
    ------
    ValueError
        Naming the first entry of A or B that overflowed and the parameter set.
    """
    _finite(params_set, *model.matrices(params_set, variant)[:2])
    return model.linear(params_set, variant)


def model_json(params_set, variant):
    """The model as a JSON-ready dict ``{"A","B","C","D","states","tf","params"}``.

    Built from :func:`bblab.model.matrices` and :func:`bblab.model.coefficients` (numpy
    only): the command does not import python-control.
    """
    A, B, C, D = model.matrices(params_set, variant)
    _finite(params_set, A, B)
    c = model.coefficients(params_set, variant)
    return {
        "variant": variant,
        "A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist(),
        "states": list(model.STATE_NAMES),
        # X(s)/V(s) = a·b / (s³ (s + p)), as model.transfer_function
        "tf": {"num": [float(c.rolling_gain * c.input_gain)],
               "den": [1.0, float(c.motor_pole), 0.0, 0.0, 0.0]},
        "params": params_set.to_dict(),
    }


def run(args):
    p = params.load(args.params)
    doc = model_json(p, args.variant)
    print(json_text(doc, why=f"is not finite (the parameter set {p.name!r} is out of "
                             "floating-point range)", allowed="parameter values that give a finite model"))
    return 0
