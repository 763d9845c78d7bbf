#!/usr/bin/env python3
# tools/stress.py - run the rig and FIL tests (and the notebooks) many times with every core busy
"""Flakiness hunt: the rig tests and the notebooks, run again and again on a loaded machine.

    python tools/stress.py                        # 20 rig runs, 3 notebook runs
    python tools/stress.py --rig-runs 20 --notebook-runs 0
    python tools/stress.py --rig-runs 0 --notebook-runs 3 --notebooks notebooks/08-rig-session.ipynb

It starts ``--busy`` competing busy processes (default: one per core, ``while True: pass``)
and, while they run, the rig and firmware-in-the-loop tests (:data:`RIG_TESTS`) ``--rig-runs``
times in a row, then the notebooks under nbval (``pytest --nbval --nbval-current-env``)
``--notebook-runs`` times. It prints one line per run and a summary: runs, failures, time.
The exit code is 1 when any run failed.

The busy processes are ended whatever happens: on a normal end, an exception, Ctrl-C or
SIGTERM (``finally``), and if this script is killed outright they notice that their parent
is gone and exit by themselves. Tests run with this checkout first on ``PYTHONPATH``, with
the interpreter running this script. Stdlib only.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The rig and FIL test files (globs, relative to the checkout).
RIG_TESTS = ("tests/test_rig_*.py", "tests/test_fil.py", "tests/test_cli_rig.py",
             "tests/test_protocol.py", "tests/test_simserver.py", "tests/test_fidelity.py")
#: Seconds after which a test that has not finished dumps its threads' stacks.
HANG_S = 300
#: A busy loop that exits once its parent (pid in argv[1], given by the parent: the child may
#: start after a parent killed at once) is gone; checked every 2**20 turns.
BUSY = ("import os, sys\n"
        "parent = int(sys.argv[1])\n"
        "n = 0\n"
        "while True:\n"
        "    n += 1\n"
        "    if not n & 0xFFFFF and os.getppid() != parent:\n"
        "        break\n")


@contextmanager
def busy(n):
    """Run ``n`` busy processes for the duration of the block; they end however it ends.

    Yields
    ------
    list of subprocess.Popen

    Examples
    --------
    >>> with busy(1) as procs:
    ...     procs[0].poll() is None
    True
    >>> procs[0].poll() is not None
    True
    """
    procs = []

    def stop(signum, frame):      # SIGTERM: unwind through the finally below
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, stop) if os.name == "posix" else None
    try:
        for _ in range(n):
            procs.append(subprocess.Popen([sys.executable, "-c", BUSY, str(os.getpid())],
                                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL))
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        for p in procs:
            p.wait()
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "")
                                                          .split(os.pathsep) if p])
    env.pop("MPLBACKEND", None)   # the notebooks use the inline backend, as in JupyterLab
    return env


def _files(patterns):
    out = []
    for pat in patterns:
        hits = sorted(ROOT.glob(pat))
        if not hits:
            raise SystemExit(f"stress: {pat!r} matches no file under {ROOT}")
        out += [str(h.relative_to(ROOT)) for h in hits]
    return out


_COUNTS = re.compile(r"(\d+) (passed|failed|errors?|skipped|xfailed|xpassed)")


def run_once(args):
    """One pytest run in the checkout; returns (ok, seconds, counts dict, failed test ids, output).

    A test that runs longer than :data:`HANG_S` has the stacks of all its threads dumped
    (pytest's ``faulthandler_timeout``), so a hang shows where it hangs.
    """
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "-o", f"faulthandler_timeout={HANG_S}", *args],
                       cwd=ROOT, env=_env(), capture_output=True, text=True)
    dt = time.perf_counter() - t0
    lines = (r.stdout + r.stderr).splitlines()
    summary = next((ln for ln in reversed(lines) if " in " in ln and _COUNTS.search(ln)), "")
    counts = {k.rstrip("s") if k.startswith("error") else k: int(v)
              for v, k in _COUNTS.findall(summary)}
    failed = [ln.split(" ", 1)[1].split(" - ")[0] for ln in lines
              if ln.startswith(("FAILED ", "ERROR "))]
    return r.returncode == 0, dt, counts, failed, lines


def series(name, runs, args, out=print, keep=None):
    """``runs`` pytest runs of ``args``; one line each; the whole output of a failed run goes
    to ``keep/<name> run <i>.txt``. Returns a dict of the figures."""
    times, bad, failures = [], 0, {}
    for i in range(1, runs + 1):
        ok, dt, counts, failed, lines = run_once(args)
        times.append(dt)
        shown = ", ".join(f"{v} {k}" for k, v in counts.items()) or "no summary"
        out(f"{name} run {i}/{runs}: {'ok  ' if ok else 'FAIL'} {dt:6.1f} s  ({shown})")
        if not ok:
            bad += 1
            for test in failed or ["(no test named: a crash or a hang)"]:
                failures[test] = failures.get(test, 0) + 1
                out(f"    failed: {test}")
            if keep is not None:
                path = Path(keep) / f"{name.split()[0]}-run-{i}.txt"
                path.write_text("\n".join(lines) + "\n", encoding="utf-8")
                out(f"    output: {path}")
            if not failed:
                out("\n".join("    | " + ln for ln in lines[-30:]))
    return {"name": name, "runs": runs, "failed_runs": bad, "failures": failures,
            "seconds": times}


def summary(results, wall_s, n_busy):
    """The closing lines: runs, failures and times per series."""
    lines = [f"stress summary ({n_busy} busy processes, {os.cpu_count()} cores, "
             f"{wall_s / 60:.1f} min in all):"]
    for r in results:
        if not r["runs"]:
            continue
        t = r["seconds"]
        lines.append(f"  {r['name']}: {r['runs']} runs, {r['failed_runs']} failed; time per run "
                     f"min {min(t):.1f} s, mean {sum(t) / len(t):.1f} s, max {max(t):.1f} s, "
                     f"total {sum(t) / 60:.1f} min")
        for test, n in sorted(r["failures"].items(), key=lambda kv: -kv[1]):
            lines.append(f"    {n} x {test}")
    return "\n".join(lines)


def main(argv=None):
    """Parse the options, load the cores, run the series, print the summary; exit code."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rig-runs", type=int, default=20, metavar="N",
                    help="runs of the rig and FIL tests (default 20; 0: none)")
    ap.add_argument("--notebook-runs", type=int, default=3, metavar="M",
                    help="runs of the notebooks under nbval (default 3; 0: skip them)")
    ap.add_argument("--notebooks", nargs="+", default=["notebooks/[0-9][0-9]-*.ipynb"],
                    metavar="PATH", help="notebooks (globs) for nbval (default: all)")
    ap.add_argument("--busy", type=int, default=os.cpu_count() or 2, metavar="K",
                    help="competing busy processes (default: one per core)")
    ap.add_argument("--pytest-args", default="", metavar="ARGS",
                    help="extra pytest arguments for the rig runs, e.g. \"-x -k lockstep\"")
    ap.add_argument("--keep", default=None, metavar="DIR",
                    help="folder for the whole output of failed runs (default: a new temporary "
                         "folder)")
    a = ap.parse_args(argv)
    for name in ("rig_runs", "notebook_runs", "busy"):
        if getattr(a, name) < 0:
            ap.error(f"--{name.replace('_', '-')} = {getattr(a, name)} is out of range; "
                     "allowed: >= 0")
    rig_args = _files(RIG_TESTS) + a.pytest_args.split()
    keep = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="bblab-stress-"))
    keep.mkdir(parents=True, exist_ok=True)
    nb_args = ["--nbval", "--nbval-current-env", *_files(a.notebooks)]
    t0 = time.perf_counter()
    results = []
    try:
        with busy(a.busy):
            print(f"stress: {a.busy} busy processes on {os.cpu_count()} cores; rig tests "
                  f"{a.rig_runs} x, notebooks {a.notebook_runs} x", flush=True)
            results.append(series("rig+FIL tests", a.rig_runs, rig_args,
                                  out=lambda s: print(s, flush=True), keep=keep))
            results.append(series("notebooks (nbval)", a.notebook_runs, nb_args,
                                  out=lambda s: print(s, flush=True), keep=keep))
    except KeyboardInterrupt:
        print("stress: interrupted", flush=True)
    print(summary(results, time.perf_counter() - t0, a.busy))
    return 1 if any(r["failed_runs"] for r in results) or len(results) < 2 else 0


if __name__ == "__main__":
    sys.exit(main())
