"""Issue 12, item 3: import costs against their baselines, measured side by side in one run.

Each command runs in a fresh interpreter, the commands in turn, ``--rounds`` times; the figure is
the median CPU time (user + system of the child, as the issue measured) and, for reference,
wall time. Targets:

* ``bblab model --json`` <= 1.2x ``python -c "import control"``;
* ``import bblab`` <= 1.5x ``import numpy, scipy.linalg, control``;
* ``import bblab.model``: printed against ``import control`` (the model layer imports
  python-control only when a ``control`` object is asked for, e.g. ``model.linear()``).

Run: ``python benchmarks/bench_imports.py [--rounds 7] [--json]``; exit code 1 when a target
is missed. ``bblab model --json`` is run as the console script does
(``from bblab.cli import main``), so it measures the checkout on PYTHONPATH.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

COMMANDS = {
    "import control": "import control",
    "bblab model --json": "import sys; from bblab.cli import main; sys.exit(main(['model', '--json']))",
    "import numpy, scipy.linalg, control": "import numpy, scipy.linalg, control",
    "import bblab": "import bblab",
    "import bblab.model": "import bblab.model",
    "import numpy": "import numpy",
}
RATIOS = [  # (what, baseline, target or None)
    ("bblab model --json", "import control", 1.2),
    ("import bblab", "import numpy, scipy.linalg, control", 1.5),
    ("import bblab.model", "import control", None),
]


def _run(code):
    before = os.times()
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = os.times()
    cpu = (after.children_user - before.children_user) + (
        after.children_system - before.children_system)
    return cpu, wall


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7, help="runs of each command (default 7)")
    ap.add_argument("--json", action="store_true", help="print JSON only")
    args = ap.parse_args(argv)
    for code in COMMANDS.values():  # warm the file cache and the bytecode
        _run(code)
    cpu = {k: [] for k in COMMANDS}
    wall = {k: [] for k in COMMANDS}
    for _ in range(args.rounds):
        for name, code in COMMANDS.items():
            c, w = _run(code)
            cpu[name].append(c)
            wall[name].append(w)
    res = {"cpu_s": {k: statistics.median(v) for k, v in cpu.items()},
           "wall_s": {k: statistics.median(v) for k, v in wall.items()}}
    res["ratios"] = {f"{a} / {b}": res["cpu_s"][a] / res["cpu_s"][b] for a, b, _ in RATIOS}
    res["targets_met"] = {f"{a} <= {t}x {b}": res["cpu_s"][a] / res["cpu_s"][b] <= t
                          for a, b, t in RATIOS if t is not None}
    if args.json:
        print(json.dumps(res, indent=2))
        return 0 if all(res["targets_met"].values()) else 1
    print(f"median of {args.rounds} fresh interpreters each (CPU = user + system; wall for "
          "reference):")
    for name in COMMANDS:
        print(f"  {name:38s} CPU {res['cpu_s'][name]:.3f} s   wall {res['wall_s'][name]:.3f} s")
    for a, b, t in RATIOS:
        r = res["cpu_s"][a] / res["cpu_s"][b]
        goal = f"(target <= {t}x)" if t is not None else "(for scale)"
        print(f"  {a} / {b}: {r:.2f}x {goal}")
    print("targets met: " + ", ".join(f"{k}={v}" for k, v in res["targets_met"].items()))
    return 0 if all(res["targets_met"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
