# diagnostics.py - one-call check of the student's environment (and, with a port, the rig)
"""``bblab.diagnose()``: what a TA asks first.

Reports the Python version, each dependency's version, whether a Jupyter kernel
is available, and, when a rig port is given, what :mod:`bblab.rig` finds there.
"""

from __future__ import annotations

import importlib
import importlib.metadata as md
import platform

__all__ = ["DEPENDENCIES", "environment_report", "diagnose"]

#: Distribution name -> import name, the runtime dependencies in pyproject.toml.
DEPENDENCIES = {"control": "control", "numpy": "numpy", "scipy": "scipy", "sympy": "sympy",
                "matplotlib": "matplotlib", "ipywidgets": "ipywidgets", "nbval": "nbval",
                "pyserial": "serial", "numba": "numba", "threadpoolctl": "threadpoolctl"}


def environment_report():
    """Versions of Python and every dependency, and the available Jupyter kernels.

    Returns
    -------
    dict
        ``python``, ``platform``, ``packages`` (name -> version or ``None`` when missing),
        ``kernels`` (list of kernel names), ``ok`` (bool: everything importable and a kernel).

    Examples
    --------
    >>> r = environment_report()
    >>> sorted(r["packages"]) == sorted(DEPENDENCIES)
    True
    """
    pkgs = {}
    for dist, mod in DEPENDENCIES.items():
        try:
            importlib.import_module(mod)
            pkgs[dist] = md.version(dist)
        except Exception:  # noqa: BLE001 - report any import failure as missing
            pkgs[dist] = None
    try:
        from jupyter_client.kernelspec import find_kernel_specs
        kernels = sorted(find_kernel_specs())
    except Exception:  # noqa: BLE001
        kernels = []
    try:
        own = md.version("bblab")
    except md.PackageNotFoundError:
        own = None
    return {"python": platform.python_version(), "platform": platform.platform(terse=True),
            "bblab": own, "packages": pkgs, "kernels": kernels,
            "ok": all(pkgs.values()) and bool(kernels)}


def diagnose(port=None, *, file=None):
    """Print the environment report and, if ``port`` is given, the rig's.

    Parameters
    ----------
    port : str, optional
        ``"sim"``, a serial port or URL; ``None`` checks the environment only.
    file : file-like, optional
        Where to print (default stdout).

    Returns
    -------
    dict
        The environment report, with a ``rig`` entry when a port was checked; ``ok`` is
        False when the environment or (with a port) the rig has a problem, and
        ``environment_ok`` covers the environment alone.
    """
    import sys

    out = file or sys.stdout
    r = environment_report()
    r["environment_ok"] = r["ok"]
    print(f"bblab {r['bblab']} on Python {r['python']}", file=out)
    for name, ver in r["packages"].items():
        print(f"  {name:<11} {ver if ver else 'MISSING: pip install ' + name}", file=out)
    print(f"  jupyter kernels: {', '.join(r['kernels']) if r['kernels'] else 'NONE (pip install ipykernel)'}",
          file=out)
    if port is not None:
        try:
            from ..rig import diagnose as rig_diagnose
        except ImportError as e:  # pragma: no cover - rig package always ships
            r["rig"] = {"error": str(e)}
        else:
            r["rig"] = rig_diagnose.diagnose_rig(port)
            for k, v in r["rig"].items():
                print(f"  rig {k}: {v}", file=out)
        rig_ok = bool(r["rig"].get("ok"))
        if not rig_ok:      # a rig that was asked for and is not there is a problem too
            r["ok"] = False
        print("rig OK" if rig_ok else f"rig on {port} has problems (see above)", file=out)
    print("environment OK" if r["environment_ok"] else "environment has problems (see above)",
          file=out)
    return r
