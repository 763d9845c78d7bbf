"""Issue 12, item 2: the tuning slider's work in the kernel, per slider move.

What the widget does per move, ``bblab.teach.tuning.tuner``, over a sweep of slider positions,
median of ``--repeat`` moves, with the process's **default BLAS threading** (one thread per
core; the benchmark sets no limit itself):

1. ``evaluate_specs(step_for_poles(sigma, omega))`` as ``bblab.teach.tuning`` runs it (its
   step functions keep their small linear algebra off BLAS threads with
   ``design.placement.single_threaded``). Target: <= 5 ms median.
   Baseline, same run: the same calls with that limit switched off (BLAS threads free, as the
   module ran before issue 12).
2. The plot: the tuner's ``StepFigure.update`` (new data in the lines of one figure, only they
   redrawn, PNG out) against rebuilding the figure as the tuner did before (``plt.subplots``,
   ``TuningStep.plot``, ``tight_layout`` and the inline backend's PNG with
   ``bbox_inches="tight"``).
3. For scale: one ``scipy.linalg.expm`` of the step's 5x5 matrix, default threads against
   one thread.

Each mode is timed in its own fresh process (its median over the moves), the processes run
alternately, ``--rounds`` of each, and the figure is the median over the rounds: timed in one
process, multi-threaded calls leave OpenBLAS's threads spinning, which slows whatever runs
next on a 2-core machine. Slider to redrawn plot in a real browser is measured by
``tests/test_browser.py`` (``build/browser-latency.json``).
Run: ``python benchmarks/bench_slider.py [--repeat 60] [--rounds 4] [--json]``; exit code 1
when missed. Works on an older checkout (PYTHONPATH): it then times what that checkout has.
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
from bblab.teach import tuning
from bblab.teach.tuning import evaluate_specs, step_for_poles

try:
    from bblab.design import placement
    from bblab.design.placement import single_threaded
except ImportError:  # an older checkout
    placement = single_threaded = None
try:
    from bblab.teach.tuner import StepFigure
except ImportError:  # an older checkout: the tuner rebuilt its figure
    StepFigure = None


def _time(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _rebuild(res):
    """The figure as the tuner drew it before issue 12: a new figure at every move."""
    import matplotlib.pyplot as plt
    from IPython.core.pylabtools import print_figure

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6), height_ratios=(2, 1.3, 1))
    res.plot(axes, tuning.REPORT_SPECS)
    fig.tight_layout()
    png = print_figure(fig, "png", bbox_inches="tight")
    plt.close(fig)
    return png


def child(mode, repeat):
    """One process: the median (s) of ``repeat`` slider moves (or expm calls) in one mode."""
    rng = np.random.default_rng(0)
    moves = [(float(s), float(w)) for s, w in rng.uniform(5.5, 6.5, (repeat, 2))]
    if mode in ("module", "threads_free"):
        if mode == "threads_free" and placement is not None:
            placement._blas_controller = lambda: None   # single_threaded() then does nothing
        move = lambda s, w: evaluate_specs(step_for_poles(s, w))  # noqa: E731
        move(6.0, 6.0)
        return statistics.median(_time(lambda s=s, w=w: move(s, w)) for s, w in moves)
    if mode in ("figure_in_place", "figure_rebuilt"):
        import matplotlib

        matplotlib.use("Agg")
        steps = [step_for_poles(s, w) for s, w in moves]
        if mode == "figure_in_place":
            fig = StepFigure(0.05, tuning.REPORT_SPECS)
            draw = fig.update
        else:
            draw = _rebuild
        draw(step_for_poles(6.0, 6.0))
        return statistics.median(_time(lambda r=r: draw(r)) for r in steps)
    sys_ = model.linear()
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = sys_.A, sys_.B[:, 0]
    M = M * 0.256  # the 256-sample jump of tuning.step_on_grid at 1 ms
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
    modes = ["module", "figure_rebuilt", "expm_default"]
    if single_threaded is not None:
        modes += ["threads_free", "expm_one"]
    if StepFigure is not None:
        modes.append("figure_in_place")
    times = {m: [] for m in modes}
    for _ in range(args.rounds):
        for m in modes:
            out = subprocess.run([sys.executable, __file__, "--child", m, "--repeat",
                                  str(args.repeat)], capture_output=True, text=True, check=True)
            times[m].append(float(out.stdout))
    ms = {m: statistics.median(v) * 1e3 for m, v in times.items()}
    res = {"step_and_verdict_default_threads_ms": ms["module"],
           "figure_rebuilt_ms": ms["figure_rebuilt"],
           "expm_default_threads_us": ms["expm_default"] * 1e3}
    if "threads_free" in ms:
        res["step_and_verdict_threads_free_ms"] = ms["threads_free"]
        res["ratio_threads_free_to_module"] = ms["threads_free"] / ms["module"]
        res["expm_one_thread_us"] = ms["expm_one"] * 1e3
    if "figure_in_place" in ms:
        res["figure_in_place_ms"] = ms["figure_in_place"]
        res["ratio_rebuilt_to_in_place"] = ms["figure_rebuilt"] / ms["figure_in_place"]
    res["targets_met"] = {"step_and_verdict_le_5_ms_default_threads": ms["module"] <= 5.0}
    if args.json:
        print(json.dumps(res, indent=2))
        return 0 if all(res["targets_met"].values()) else 1
    print(f"per slider move, median of {args.repeat} moves per process, median of "
          f"{args.rounds} processes run alternately, default BLAS threading:")
    print(f"  step_for_poles + evaluate_specs as bblab.teach.tuning runs them: "
          f"{ms['module']:.2f} ms (target <= 5 ms)")
    if "threads_free" in ms:
        print(f"    the same with BLAS threads free (the module before issue 12): "
              f"{ms['threads_free']:.2f} ms: {res['ratio_threads_free_to_module']:.1f}x slower")
        print(f"    one expm of the 5x5 step matrix: {res['expm_default_threads_us']:.0f} us "
              f"with default threads, {res['expm_one_thread_us']:.0f} us on one thread")
    print(f"  the plot, rebuilt as a new figure (the tuner before issue 12): "
          f"{ms['figure_rebuilt']:.1f} ms")
    if "figure_in_place" in ms:
        print(f"  the plot, one figure updated in place (StepFigure.update): "
              f"{ms['figure_in_place']:.1f} ms: {res['ratio_rebuilt_to_in_place']:.1f}x faster")
    print("targets met: " + ", ".join(f"{k}={v}" for k, v in res["targets_met"].items()))
    return 0 if all(res["targets_met"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
