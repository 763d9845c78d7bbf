"""Issue 12, item 1: the simulation core against its baselines, measured side by side in one run.

1. One nonlinear 5 s run at 100 Hz (±12 V saturation): ``bblab.simulate.simulate`` against
   scipy ``solve_ivp`` (RK45, default tolerances) of the same continuous loop, the two timed
   alternately, median of ``--repeat`` each. Target: >= 5x.
2. A batch of 1,000 x 5 s nonlinear loops at 100 Hz (±12 V, PWM quantization, Coulomb
   friction), ``bblab.simulate.batch.monte_carlo``, per run, against
   a. ``solve_ivp`` of the continuous loop, one run at a time: target >= 100x, against the
      smooth loop of item 1 (no PWM or friction, which solve_ivp integrates 3-6x faster:
      the conservative figure; the same loop with PWM and friction is printed too);
   b. python-control ``input_output_response`` of an nlsys/interconnect model of it on a
      1 ms grid: target >= 5,000x.
   The baselines are timed on ``--baseline-runs`` runs, each followed by a timing of the
   batch, and extrapolated per run (the output says so); the batch figure is the median of
   its timings. The 100x target is judged on the median of the paired ratios (each solve_ivp
   run against the batch timed right after it), which a shared machine's changing load moves
   least; the ratio of the two medians is printed too.
3. Memory: tracemalloc's peak during that batch per scenario and sample. Target <= 10 B.
4. The first call in a fresh interpreter, compile included: ``simulate`` of item 1 in a new
   process with an empty numba cache (the first call on a machine), then again with the cache
   it left (every later kernel). Target < 2 s. (With no cache a process runs the numpy
   engine and compiles the kernel in a background thread; the time until ``kernel.warm()``
   has it ready is printed too.) Items 1-3 run on the kernel (``kernel.warm()`` first).

Run: ``python benchmarks/bench_core.py [--n 1000] [--repeat 15] [--baseline-runs 8] [--json]``
(about a minute). Exit code 1 when a target is missed. Works on an older checkout too
(PYTHONPATH), so that before and after are measured the same way.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc

import control
import numpy as np
import scipy.integrate

from bblab import design, model
from bblab.simulate import plant_coefficients, simulate
from bblab.simulate.batch import monte_carlo, sample_coefficients
from bblab.simulate.blocks import Friction

DURATION_S, RATE_HZ, MU_C, R = 5.0, 100.0, 0.01, 0.05
PWM_CPV = 255.0 / 12.0
SINGLE = {"nonlinear": True, "saturation_V": 12.0}
BATCH = {"nonlinear": True, "saturation_V": 12.0, "pwm": True, "friction": Friction(MU_C)}


def loop_rhs(K, Nbar, co, *, pwm, friction):
    """The continuous loop u = Nbar·r − K·x (saturated, optionally quantized), plain floats."""
    a, c, p, b = (float(co[k]) for k in ("a", "c", "p", "b"))
    k0, k1, k2, k3 = (float(k) for k in K)

    def f(t, s):
        x, v, th, om = s
        u = Nbar * R - (k0 * x + k1 * v + k2 * th + k3 * om)
        u = 12.0 if u > 12.0 else (-12.0 if u < -12.0 else u)
        if pwm:
            cc = u * PWM_CPV
            u = math.copysign(math.floor(abs(cc) + 0.5), cc) / PWM_CPV
        acc = a * math.sin(th) + c * x * om * om
        if friction:
            acc -= MU_C * (1.0 if v > 0 else (-1.0 if v < 0 else 0.0))
        return [v, acc, om, -p * om + b * u]

    return f


def solve_ivp_run(f, T):
    return scipy.integrate.solve_ivp(f, (0.0, DURATION_S), [0.0, 0.0, 0.0, 0.0], t_eval=T)


def control_loop(K, Nbar):
    """python-control nlsys/interconnect model of the continuous loop (as bench_simulate.py)."""
    co = plant_coefficients()

    def plant_rhs(t, s, u, params):
        x, v, th, om = s
        a, p, b = params.get("a", co["a"]), params.get("p", co["p"]), params.get("b", co["b"])
        c = params.get("c", co["c"])
        return [v, a * np.sin(th) + c * x * om * om - MU_C * np.sign(v), om, -p * om + b * u[0]]

    def ctrl_out(t, s, u, params):
        r, x, v, th, om = u
        val = float(np.clip(Nbar * r - (K[0] * x + K[1] * v + K[2] * th + K[3] * om), -12, 12))
        return [math.copysign(math.floor(abs(val * PWM_CPV) + 0.5), val) / PWM_CPV]

    plant = control.nlsys(plant_rhs, None, inputs=["u"], outputs=["x", "v", "th", "om"],
                          states=4, name="plant")
    ctrl = control.nlsys(None, ctrl_out, inputs=["r", "x", "v", "th", "om"], outputs=["u"],
                         name="ctrl")
    return control.interconnect([plant, ctrl], inputs=["r"], outputs=["x", "u"], name="loop")


def bench_single(d, repeat):
    T = np.arange(round(DURATION_S * RATE_HZ) + 1) / RATE_HZ
    f = loop_rhs(d.K, d.Nbar, plant_coefficients(), pwm=False, friction=False)
    simulate(d, duration_s=DURATION_S, **SINGLE)  # warm-up (compile or load, caches)
    solve_ivp_run(f, T)
    tb, ti = [], []
    for _ in range(repeat):  # alternately, so that both see the same load
        t0 = time.perf_counter()
        simulate(d, duration_s=DURATION_S, **SINGLE)
        tb.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        solve_ivp_run(f, T)
        ti.append(time.perf_counter() - t0)
    b, i = statistics.median(tb), statistics.median(ti)
    return {"bblab_s": b, "solve_ivp_s": i, "ratio": i / b}


def bench_batch(d, n, baseline_runs):
    monte_carlo(d, n=4, duration_s=0.2, **BATCH)  # warm-up
    co = sample_coefficients(n, 0.1, 0)
    T = np.arange(round(DURATION_S * RATE_HZ) + 1) / RATE_HZ
    T1 = np.arange(round(DURATION_S * 1000) + 1) / 1000.0
    loop = control_loop(d.K, d.Nbar)
    runs = []

    def batch():
        t0 = time.perf_counter()
        b = monte_carlo(d, n=n, spread=0.1, seed=0, duration_s=DURATION_S, rate_hz=RATE_HZ,
                        **BATCH)
        runs.append(time.perf_counter() - t0)
        return b

    b = batch()
    ivp, smooth, ctl = [], [], []
    for i in range(baseline_runs):
        prm = {k: float(co[k][i]) for k in ("a", "c", "p", "b")}
        t0 = time.perf_counter()
        solve_ivp_run(loop_rhs(d.K, d.Nbar, prm, pwm=True, friction=True), T)
        ivp.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        solve_ivp_run(loop_rhs(d.K, d.Nbar, prm, pwm=False, friction=False), T)
        smooth.append(time.perf_counter() - t0)
        if i < max(1, baseline_runs // 2):
            t0 = time.perf_counter()
            control.input_output_response(loop, T1, np.full(T1.size, R), params=prm)
            ctl.append(time.perf_counter() - t0)
        batch()
    per_run = statistics.median(runs) / n
    # each baseline run against the batch timed right after it (the same load, within a second
    # or two): the median of these paired ratios is the figure least moved by a shared
    # machine's load changing during the benchmark
    paired = [smooth[i] / (runs[i + 1] / n) for i in range(baseline_runs)]
    tracemalloc.start()
    try:
        monte_carlo(d, n=n, spread=0.1, seed=0, duration_s=DURATION_S, rate_hz=RATE_HZ, **BATCH)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return {
        "n": n,
        "batch_s": statistics.median(runs),
        "batch_timings_s": runs,
        "per_run_s": per_run,
        "solve_ivp_per_run_s": statistics.median(smooth),
        "solve_ivp_same_blocks_per_run_s": statistics.median(ivp),
        "solve_ivp_runs_timed": len(ivp),
        "control_per_run_s": statistics.median(ctl),
        "control_runs_timed": len(ctl),
        "ratio_solve_ivp": statistics.median(smooth) / per_run,
        "ratio_solve_ivp_paired": statistics.median(paired),
        "ratio_solve_ivp_pairs": paired,
        "ratio_solve_ivp_same_blocks": statistics.median(ivp) / per_run,
        "ratio_control": statistics.median(ctl) / per_run,
        "bytes_per_scenario_sample": peak / (n * T.size),
        "settled_fraction": b.summary()["settled_fraction"],
    }


_FIRST = """
import time
t0 = time.perf_counter()
from bblab import design, model
from bblab.simulate import simulate
d = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])
t1 = time.perf_counter()
simulate(d, duration_s=5.0, nonlinear=True, saturation_V=12.0)
t2 = time.perf_counter()
try:
    from bblab.simulate import kernel
    kernel.warm()
except ImportError:
    pass
t3 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t1)
"""


def bench_first_call():
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = {}
        for label in ("cold", "cached"):
            p = subprocess.run([sys.executable, "-c", _FIRST], env=env, capture_output=True,
                               text=True, check=True)
            imp, call, ready = (float(v) for v in p.stdout.split())
            out[f"{label}_first_call_s"] = call
            out[f"{label}_import_s"] = imp
            out[f"{label}_kernel_ready_s"] = ready
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="batch size (default 1000)")
    ap.add_argument("--repeat", type=int, default=15, help="single-run repeats (default 15)")
    ap.add_argument("--baseline-runs", type=int, default=8,
                    help="solve_ivp runs timed for the batch, each followed by a timing of "
                         "the batch (default 8; half as many python-control runs)")
    ap.add_argument("--json", action="store_true", help="print JSON only")
    args = ap.parse_args(argv)
    d = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])
    try:
        from bblab.simulate import kernel

        backend = "compiled (numba)" if kernel.warm() is not None else "numpy"
    except ImportError:
        backend = "numpy (no kernel in this checkout)"
    res = {"backend": backend, "first_call": bench_first_call(),
           "single": bench_single(d, args.repeat),
           "batch": bench_batch(d, args.n, args.baseline_runs)}
    s, b, f = res["single"], res["batch"], res["first_call"]
    targets = {
        "single_ge_5x_solve_ivp": s["ratio"] >= 5,
        "batch_ge_100x_solve_ivp": b["ratio_solve_ivp_paired"] >= 100,
        "batch_ge_5000x_control": b["ratio_control"] >= 5000,
        "memory_le_10_B": b["bytes_per_scenario_sample"] <= 10,
        "first_call_cold_lt_2_s": f["cold_first_call_s"] < 2,
        "first_call_cached_lt_2_s": f["cached_first_call_s"] < 2,
    }
    res["targets_met"] = targets
    if args.json:
        print(json.dumps(res, indent=2))
        return 0 if all(targets.values()) else 1
    print(f"engine: {backend}")
    print(f"One nonlinear {DURATION_S:g} s run at {RATE_HZ:g} Hz (+-12 V), median of "
          f"{args.repeat}, timed alternately:")
    print(f"  bblab simulate {s['bblab_s'] * 1e3:.2f} ms, solve_ivp of the continuous loop "
          f"{s['solve_ivp_s'] * 1e3:.2f} ms: ratio {s['ratio']:.1f}x (target >= 5x)")
    print(f"Batch of {b['n']} x {DURATION_S:g} s (+-12 V, PWM, Coulomb friction): "
          f"{b['batch_s']:.3f} s = {b['per_run_s'] * 1e3:.3f} ms per run "
          f"(median of {len(b['batch_timings_s'])} timings)")
    print(f"  solve_ivp one run at a time, the smooth loop: {b['solve_ivp_per_run_s'] * 1e3:.1f} "
          f"ms per run (timed on {b['solve_ivp_runs_timed']} runs): ratio of the medians "
          f"{b['ratio_solve_ivp']:.0f}x; median of the {len(b['ratio_solve_ivp_pairs'])} "
          f"ratios of each baseline run to the batch timed right after it "
          f"{b['ratio_solve_ivp_paired']:.0f}x (target >= 100x; pairs "
          + ", ".join(f"{r:.0f}" for r in b["ratio_solve_ivp_pairs"]) + ")")
    print(f"  solve_ivp of the same loop (PWM, friction): "
          f"{b['solve_ivp_same_blocks_per_run_s'] * 1e3:.1f} ms per run: ratio "
          f"{b['ratio_solve_ivp_same_blocks']:.0f}x")
    print(f"  python-control input_output_response, 1 ms grid: "
          f"{b['control_per_run_s']:.2f} s per run (timed on {b['control_runs_timed']} runs): "
          f"ratio {b['ratio_control']:.0f}x (target >= 5000x)")
    print(f"  memory: {b['bytes_per_scenario_sample']:.2f} B per scenario-sample (tracemalloc "
          "peak; target <= 10 B)")
    print(f"First simulate() call in a fresh interpreter (imports {f['cold_import_s']:.2f} s "
          "before it):")
    print(f"  empty numba cache (first call on a machine): {f['cold_first_call_s']:.2f} s; "
          f"with the cache it left: {f['cached_first_call_s']:.2f} s (target < 2 s)")
    print(f"  the compiled kernel ready (kernel.warm()) {f['cold_kernel_ready_s']:.1f} s after "
          f"the first call with an empty cache, {f['cached_kernel_ready_s']:.1f} s with it")
    print("targets met: " + ", ".join(f"{k}={v}" for k, v in targets.items()))
    return 0 if all(targets.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
