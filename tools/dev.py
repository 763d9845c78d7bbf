#!/usr/bin/env python3
# tools/dev.py - one-command setup for students (lab) and developers/CI (test); stdlib only
"""Set up a local virtual environment in ``.venv`` and run the lab or the tests.

    python tools/dev.py lab     # install bblab[lab] and open JupyterLab on notebooks/ (simulated rig)
    python tools/dev.py test    # install bblab[test] and run the whole test suite, notebooks included

Works the same on Linux, macOS and Windows; needs only Python >= 3.10 with pip and venv.
Set BBLAB_VENV to use another environment folder.
"""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = Path(os.environ.get("BBLAB_VENV", ROOT / ".venv"))


def venv_python():
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def run(*cmd, **kw):
    print("+", " ".join(str(c) for c in cmd), flush=True)
    return subprocess.run([str(c) for c in cmd], cwd=ROOT, **kw).returncode


def setup(extra):
    if not venv_python().exists():
        print(f"creating virtual environment {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    py = venv_python()
    quiet = ["-q"] if os.environ.get("CI") else []
    rc = run(py, "-m", "pip", "install", *quiet, "--upgrade", "pip")
    rc = rc or run(py, "-m", "pip", "install", *quiet, "-e", f".[{extra}]")
    if rc:
        sys.exit(rc)
    return py


def lab():
    py = setup("lab")
    env = dict(os.environ)
    env.setdefault("BBLAB_PORT", "sim")   # the simulated rig is the default everywhere
    return run(py, "-m", "jupyterlab", "--notebook-dir", ROOT / "notebooks", env=env)


def test():
    py = setup("test")
    rc = run(py, "-m", "ruff", "check", ".")          # lint, notebooks included (STYLE.md)
    rc = run(py, "-m", "pytest", "tests", "bblab", "--doctest-modules") or rc
    nbs = sorted((ROOT / "notebooks").glob("[0-9][0-9]-*.ipynb"))
    if nbs:
        # twice in a row: stored outputs must not drift between runs
        for _ in range(2):
            rc = rc or run(py, "-m", "pytest", "--nbval", "--nbval-current-env", "-p", "no:cacheprovider",
                           "--nbval-cell-timeout=300", "notebooks")
    return rc


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] not in ("lab", "test"):
        print(__doc__)
        sys.exit(2)
    sys.exit(lab() if sys.argv[1] == "lab" else test())
