"""Issue 12, item 4: the whole notebook suite under nbval, an old checkout against a new one.

Runs ``pytest --nbval --nbval-current-env notebooks`` (as ``tools/dev.py test`` does) in each
checkout, alternately, ``--rounds`` times, on the same machine and interpreter: each run
imports its own checkout's bblab (``PYTHONPATH``, handed on to the notebooks' kernels). The
figure is the median wall time of each side and their ratio, new / old (target <= 60 %); the
CPU time of the runs (user + system of pytest and its kernels) is printed too. Before the
rounds the new checkout's compiled simulation kernel is warmed, as ``tools/dev.py`` does after
an install, so that no timed run compiles it. Session logs of notebook 08 go to a temporary
folder (``BBLAB_LOG_DIR``), not into either checkout.

Run: ``python benchmarks/bench_notebooks.py --old PATH --new PATH [--rounds 2] [--json]``
(each run takes minutes), e.g. with the old commit checked out by
``git worktree add --detach /tmp/bblab-old <commit>``. Exit code 1 when the target is missed
or a run fails.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

NBVAL = ["-m", "pytest", "--nbval", "--nbval-current-env", "-p", "no:cacheprovider",
         "--nbval-cell-timeout=600", "-q", "notebooks"]
WARM = "import bblab.simulate.kernel as k; k.warm()"


def _env(checkout, log_dir):
    env = dict(os.environ)
    env.pop("MPLBACKEND", None)   # the notebooks run with the inline backend, as in Jupyter
    env["PYTHONPATH"] = str(checkout)
    env["BBLAB_LOG_DIR"] = log_dir
    env.setdefault("BBLAB_PORT", "sim")
    return env


def run_suite(checkout, log_dir):
    """One nbval run of the checkout's notebooks: wall and CPU seconds, and pytest's summary."""
    before = os.times()
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, *NBVAL], cwd=checkout, env=_env(checkout, log_dir),
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = os.times()
    cpu = (after.children_user - before.children_user) + (
        after.children_system - before.children_system)
    lines = [ln for ln in p.stdout.strip().splitlines() if ln.strip()]
    summary = lines[-1] if lines else p.stderr.strip()[-200:]
    return {"wall_s": wall, "cpu_s": cpu, "returncode": p.returncode,
            "summary": re.sub(r"=+", "", summary).strip()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, type=Path, help="the old checkout (the baseline)")
    ap.add_argument("--new", required=True, type=Path, help="the new checkout")
    ap.add_argument("--rounds", type=int, default=2, help="runs of each suite (default 2)")
    ap.add_argument("--json", action="store_true", help="print JSON only")
    args = ap.parse_args(argv)
    sides = {"old": args.old.resolve(), "new": args.new.resolve()}
    for name, path in sides.items():
        if not (path / "notebooks").is_dir():
            ap.error(f"--{name} {path}: no notebooks/ folder")
    with tempfile.TemporaryDirectory(prefix="bblab-bench-nb-") as log_dir:
        for path in sides.values():   # the compiled kernel ready (a checkout without it: no-op)
            subprocess.run([sys.executable, "-c", f"try:\n {WARM}\nexcept ImportError:\n pass"],
                           cwd=path, env=_env(path, log_dir), check=True)
        runs = {name: [] for name in sides}
        for i in range(args.rounds):
            order = list(sides) if i % 2 == 0 else list(reversed(sides))
            for name in order:
                r = run_suite(sides[name], log_dir)
                runs[name].append(r)
                if not args.json:
                    print(f"round {i + 1} {name}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s "
                          f"CPU ({r['summary']})", flush=True)
    med = {name: {k: statistics.median(r[k] for r in rs) for k in ("wall_s", "cpu_s")}
           for name, rs in runs.items()}
    res = {"old": str(sides["old"]), "new": str(sides["new"]), "runs": runs, "median": med,
           "ratio_wall": med["new"]["wall_s"] / med["old"]["wall_s"],
           "ratio_cpu": med["new"]["cpu_s"] / med["old"]["cpu_s"]}
    ok = all(r["returncode"] == 0 for rs in runs.values() for r in rs)
    res["targets_met"] = {"suite_le_60_pct_of_old": res["ratio_wall"] <= 0.60, "all_runs_pass": ok}
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"median of {args.rounds} runs each, alternating:")
        for name in sides:
            print(f"  {name} ({sides[name]}): {med[name]['wall_s']:.1f} s wall, "
                  f"{med[name]['cpu_s']:.1f} s CPU")
        print(f"  new / old: {100 * res['ratio_wall']:.0f} % of the wall time (target <= 60 %), "
              f"{100 * res['ratio_cpu']:.0f} % of the CPU time")
        print("targets met: " + ", ".join(f"{k}={v}" for k, v in res["targets_met"].items()))
    return 0 if all(res["targets_met"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
