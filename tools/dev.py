#!/usr/bin/env python3
# tools/dev.py - one-command setup for students (lab) and developers/CI (test); stdlib only
"""Set up a local virtual environment in ``.venv`` and run the lab or the tests.

    python tools/dev.py lab [--solutions] [--reinstall] [JUPYTERLAB ARGS ...]
    python tools/dev.py test [--reinstall] [PYTEST ARGS ...]

lab    install bblab[lab] and open JupyterLab on the student versions of the notebooks in
       student/ (generated there on first launch; a notebook already in student/ is never
       overwritten, only missing ones are generated). The simulated rig is the default
       (BBLAB_PORT=sim).
         --solutions   open the reference notebooks in notebooks/ instead (instructors)
         anything else goes to `jupyter lab`, e.g. --no-browser --port 8899
         (JupyterLab's own options: python tools/dev.py lab --help-all)
       As root (containers, JupyterHub images) --allow-root is added when not given.
test   install bblab[test] and run the whole test suite: ruff, the unit tests and doctests,
       then every notebook under nbval, twice. PYTEST ARGS, when given, replace the
       arguments of the unit-test run (default: tests bblab --doctest-modules).

pip runs only when the environment is new or pyproject.toml changed since the last
successful install of that extra (a stamp file in the environment records it), so a
relaunch works offline; --reinstall forces pip. After an install the simulation kernel is
compiled once (numba's cache), so that the first notebook run does not wait for it.

Works the same on Linux, macOS and Windows; needs only Python >= 3.10 with pip and venv.
Set BBLAB_VENV to use another environment folder.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = Path(os.environ.get("BBLAB_VENV", ROOT / ".venv"))
STUDENT_DIR = "student"        # at the repository root, gitignored: the students' own copies
REFERENCE_DIR = "notebooks"    # the reference solutions
UNIT_TEST_ARGS = ("tests", "bblab", "--doctest-modules")


def venv_python():
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def run(*cmd, **kw):
    print("+", " ".join(str(c) for c in cmd), flush=True)
    return subprocess.run([str(c) for c in cmd], cwd=ROOT, **kw).returncode


def create_venv():
    print(f"creating virtual environment {VENV}", flush=True)
    venv.EnvBuilder(with_pip=True).create(VENV)


# --- install only when needed ----------------------------------------------------------------

def stamp_path(extra):
    """The file in the environment recording the last successful install of ``.[extra]``."""
    return VENV / f".bblab-install-{extra}"


def stamp_text():
    """What the stamp holds: sha256 of pyproject.toml and its path, in ``sha256sum`` format.

    The path is there because the install is editable: a checkout moved elsewhere reinstalls.
    """
    pyproject = ROOT / "pyproject.toml"
    digest = hashlib.sha256(pyproject.read_bytes()).hexdigest()
    return f"{digest}  {pyproject}\n"


def install_needed(extra, reinstall=False):
    """Why pip must run for ``.[extra]`` (a short reason), or None when it need not."""
    if reinstall:
        return "--reinstall given"
    stamp = stamp_path(extra)
    if not stamp.is_file():
        return f"no successful install of bblab[{extra}] recorded in {VENV}"
    if stamp.read_text(encoding="utf-8") != stamp_text():
        return "pyproject.toml changed since the last install"
    return None


def setup(extra, reinstall=False):
    if not venv_python().exists():
        create_venv()
        for stale in VENV.glob(".bblab-install-*"):   # from a broken environment at the same path
            stale.unlink()
    py = venv_python()
    reason = install_needed(extra, reinstall)
    if reason is None:
        print(f"bblab[{extra}] is up to date in {VENV} (pyproject.toml unchanged): "
              "not running pip; --reinstall forces it", flush=True)
        return py
    print(f"installing bblab[{extra}]: {reason}", flush=True)
    stamp = stamp_path(extra)
    if stamp.exists():
        stamp.unlink()          # a failed install must not leave a valid stamp behind
    quiet = ["-q"] if os.environ.get("CI") else []
    rc = run(py, "-m", "pip", "install", *quiet, "--upgrade", "pip")
    rc = rc or run(py, "-m", "pip", "install", *quiet, "-e", f".[{extra}]")
    if rc:
        sys.exit(rc)
    stamp.write_text(stamp_text(), encoding="utf-8")
    warm_kernel(py)
    return py


# bblab's compiled simulation kernel (numba, cache=True): compiled once into numba's cache
WARM_CODE = ("import bblab.simulate.kernel as k; t = k.warm(); "
             "print('simulation kernel ready' if t is not None else "
             "'numba not available: simulations run on numpy')")


def warm_kernel(py):
    """Compile bblab's simulation kernel into numba's cache, after an install only.

    Without it the first notebook run on a machine would run on numpy while the kernel
    compiles in the background. A failure only warns: the simulations then run on numpy.
    """
    print("compiling bblab's simulation kernel (once after an install; about a minute at most)",
          flush=True)
    if run(py, "-c", WARM_CODE):
        print("warning: the simulation kernel did not compile; simulations will run on numpy "
              "(slower) until it does", file=sys.stderr, flush=True)


# --- lab --------------------------------------------------------------------------------------

def is_root():
    return hasattr(os, "geteuid") and os.geteuid() == 0


def allows_root(args):
    return any(a == "--allow-root" or a.startswith(("--allow-root=", "--ServerApp.allow_root"))
               for a in args)


def ensure_student_versions(py):
    """Generate into student/ the student versions of the notebooks missing there.

    ``bblab student-version`` writes every notebook of its source, so it runs into a temporary
    folder and only the notebooks that student/ lacks are copied; a notebook already in
    student/ (a student's work) is never touched. The notebooks need no file beside them (data
    come through the bblab package), so notebooks are all there is to copy.

    Returns ``(generated, kept)``, two lists of file names.
    """
    ref, out = ROOT / REFERENCE_DIR, ROOT / STUDENT_DIR
    names = sorted(p.name for p in ref.glob("*.ipynb") if p.is_file())
    kept = [n for n in names if (out / n).exists()]
    missing = [n for n in names if n not in kept]
    generated = []
    if missing:
        with tempfile.TemporaryDirectory(prefix="bblab-student-") as tmp:
            rc = run(py, "-m", "bblab", "student-version", ref, "--out", tmp,
                     stdout=subprocess.DEVNULL)
            if rc:
                print(f"could not generate the student versions (exit {rc}); "
                      "`python tools/dev.py lab --solutions` opens the reference notebooks",
                      file=sys.stderr, flush=True)
                sys.exit(rc)
            out.mkdir(parents=True, exist_ok=True)
            for name in missing:
                try:
                    with open(Path(tmp) / name, "rb") as src, open(out / name, "xb") as dst:
                        shutil.copyfileobj(src, dst)     # "x": never overwrite
                except FileExistsError:
                    kept.append(name)
                else:
                    generated.append(name)
    kept.sort()
    if generated:
        print(f"generated in {STUDENT_DIR}/: {', '.join(generated)}", flush=True)
    if kept:
        print(f"kept as they are in {STUDENT_DIR}/ (your work is never overwritten): "
              f"{', '.join(kept)}", flush=True)
    return generated, kept


def lab_command(py, args, solutions=False):
    """The `jupyter lab` command line: folder to open, --allow-root as root, then ``args``."""
    folder = ROOT / (REFERENCE_DIR if solutions else STUDENT_DIR)
    cmd = [py, "-m", "jupyterlab", "--notebook-dir", folder]
    if is_root() and not allows_root(args):
        print("running as root (as in containers and JupyterHub images): adding --allow-root",
              flush=True)
        cmd.append("--allow-root")
    return cmd + list(args)


def lab(args=(), solutions=False, reinstall=False):
    py = setup("lab", reinstall)
    if solutions:
        print(f"opening the reference solutions in {REFERENCE_DIR}/ (instructor view)", flush=True)
    else:
        ensure_student_versions(py)
        print(f"opening the student versions in {STUDENT_DIR}/ "
              f"(--solutions opens the reference notebooks in {REFERENCE_DIR}/)", flush=True)
    env = dict(os.environ)
    env.setdefault("BBLAB_PORT", "sim")   # the simulated rig is the default everywhere
    return run(*lab_command(py, args, solutions), env=env)


# --- test -------------------------------------------------------------------------------------

def test(args=(), reinstall=False):
    py = setup("test", reinstall)
    rc = run(py, "-m", "ruff", "check", ".")          # lint, notebooks included (STYLE.md)
    rc = run(py, "-m", "pytest", *(args or UNIT_TEST_ARGS)) or rc
    nbs = sorted((ROOT / "notebooks").glob("[0-9][0-9]-*.ipynb"))
    if nbs:
        # twice in a row: stored outputs must not drift between runs
        for _ in range(2):
            rc = rc or run(py, "-m", "pytest", "--nbval", "--nbval-current-env", "-p", "no:cacheprovider",
                           "--nbval-cell-timeout=300", "notebooks")
    return rc


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("lab", "test"):
        print(__doc__)
        return 2
    command, rest = argv[0], argv[1:]
    if "-h" in rest or "--help" in rest:
        print(__doc__)
        return 0
    reinstall = "--reinstall" in rest
    rest = [a for a in rest if a != "--reinstall"]
    if command == "lab":
        solutions = "--solutions" in rest
        rest = [a for a in rest if a != "--solutions"]
        return lab(rest, solutions=solutions, reinstall=reinstall)
    return test(rest, reinstall=reinstall)


if __name__ == "__main__":
    sys.exit(main())
