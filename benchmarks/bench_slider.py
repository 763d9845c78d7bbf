"""Issue 12, item 2 (its small-linear-algebra part): the tuning slider's computation.

What the widget computes per slider move, ``evaluate_specs(step_for_poles(sigma, omega))``
(``bblab.teach.tuning``), with the process's default BLAS threading (one thread per core),
over a sweep of slider positions, median of ``--repeat`` moves:

1. as ``bblab.teach.tuning`` runs it today;
2. inside ``bblab.design.placement.single_threaded()``, as the tuning module is to run it
   (the low-level part of item 2; the teach layer wraps its calls);
3. for scale: one ``scipy.linalg.expm`` of the step's 5x5 matrix, default threads against
   one thread.

Each is timed in its own fresh process (its median over the moves), the processes run
alternately, ``--rounds`` of each, and the figure is the median over the rounds: timed in one
process, the multi-threaded calls leave OpenBLAS's threads spinning, which slows whatever runs
next on a 2-core machine. Target: <= 5 ms median.
Run: ``python benchmarks/bench_slider.py [--repeat 60] [--rounds 4] [--json]``; exit code 1
when missed. Works on an older checkout (PYTHONPATH): it then times item 1 only.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

import numpy as np
import scipy.linalg

from bblab import model
from bblab.teach.tuning import evaluate_specs, step_for_poles

try:
    from bblab.design.placement import single_threaded
except ImportError:  # an older checkout
    single_threaded = None


def _time(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def child(mode, repeat):
    """One process: the median (s) of ``repeat`` slider moves, or of expm, in one mode."""
    rng = np.random.default_rng(0)
    moves = [(float(s), float(w)) for s, w in rng.uniform(4.0, 8.0, (repeat, 2))]
    sys_ = model.linear()
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = sys_.A, sys_.B[:, 0]
    M = M * 0.256  # the 256-sample jump of tuning.step_on_grid at 1 ms
    if mode in ("today", "wrapped"):
        def move(s, w):
            if mode == "wrapped":
                with single_threaded():
                    return evaluate_specs(step_for_poles(s, w))
            return evaluate_specs(step_for_poles(s, w))

        move(6.0, 6.0)
        return statistics.median(_time(lambda s=s, w=w: move(s, w)) for s, w in moves)
    if mode == "expm_one":
        with single_threaded():
            scipy.linalg.expm(M)
            return statistics.median(_time(lambda: scipy.linalg.expm(M)) for _ in moves)
    scipy.linalg.expm(M)
    return statistics.median(_time(lambda: scipy.linalg.expm(M)) for _ in moves)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=60, help="slider moves per process (60)")
    ap.add_argument("--rounds", type=int, default=4, help="processes per mode (default 4)")
    ap.add_argument("--json", action="store_true", help="print JSON only")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(child(args.child, args.repeat))
        return 0
    modes = ["today", "expm_default"]
    if single_threaded is not None:
        modes += ["wrapped", "expm_one"]
    times = {m: [] for m in modes}
    for _ in range(args.rounds):
        for m in modes:
            out = subprocess.run([sys.executable, __file__, "--child", m, "--repeat",
                                  str(args.repeat)], capture_output=True, text=True, check=True)
            times[m].append(float(out.stdout))
    med = {m: statistics.median(v) for m, v in times.items()}
    res = {"today_median_ms": med["today"] * 1e3,
           "expm_default_threads_us": med["expm_default"] * 1e6}
    if single_threaded is not None:
        res["single_threaded_median_ms"] = med["wrapped"] * 1e3
        res["expm_one_thread_us"] = med["expm_one"] * 1e6
        res["ratio_today_to_single_threaded"] = med["today"] / med["wrapped"]
    best = res.get("single_threaded_median_ms", res["today_median_ms"])
    res["targets_met"] = {"slider_le_5_ms": best <= 5.0}
    if args.json:
        print(json.dumps(res, indent=2))
        return 0 if all(res["targets_met"].values()) else 1
    print(f"step_for_poles + evaluate_specs, median of {args.repeat} slider moves per process, "
          f"median of {args.rounds} processes, default BLAS threading:")
    print(f"  as bblab.teach.tuning runs it today: {res['today_median_ms']:.2f} ms")
    if single_threaded is not None:
        print(f"  inside design.placement.single_threaded(): "
              f"{res['single_threaded_median_ms']:.2f} ms "
              f"({res['ratio_today_to_single_threaded']:.1f}x faster; target <= 5 ms)")
        print(f"  one expm of the 5x5 step matrix: {res['expm_default_threads_us']:.0f} us with "
              f"default threads, {res['expm_one_thread_us']:.0f} us on one thread")
    else:
        print(f"  (no single_threaded in this checkout) one expm of the 5x5 step matrix: "
              f"{res['expm_default_threads_us']:.0f} us")
    print("targets met: " + ", ".join(f"{k}={v}" for k, v in res["targets_met"].items()))
    return 0 if all(res["targets_met"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
