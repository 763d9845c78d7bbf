"""Tests for bblab.batch: the vectorised Monte-Carlo equals runs done one by one."""

import numpy as np
import pytest

from bblab import design, model
from bblab.core.metrics import step_metrics
from bblab.simulate import plant_coefficients, simulate
from bblab.simulate.batch import monte_carlo, sample_coefficients
from bblab.simulate.blocks import Backlash, Friction

D2 = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])
BLOCKS = {
    "nonlinear": True,
    "saturation_V": 12.0,
    "pwm": True,
    "friction": Friction(0.01, 0.02),
    "backlash": Backlash(0.005),
    "velocity": "difference",
    "alpha": 0.3,
    "deadzone_V": 0.1,
}


def test_sampling():
    nom = plant_coefficients()
    co = sample_coefficients(500, 0.1, seed=2)
    for k in ("a", "p", "b"):
        f = co[k] / nom[k]
        assert np.all(np.abs(f - 1) <= 0.1) and np.std(f) > 0.04
    np.testing.assert_allclose(co["c"] / co["a"], nom["c"] / nom["a"])
    again = sample_coefficients(500, 0.1, seed=2)
    np.testing.assert_array_equal(co["a"], again["a"])
    assert not np.array_equal(co["a"], sample_coefficients(500, 0.1, seed=3)["a"])
    with pytest.raises(ValueError, match="spread"):
        sample_coefficients(5, 1.5)
    with pytest.raises(ValueError, match="n = 0"):
        sample_coefficients(0)


def test_batch_equals_one_by_one():
    b = monte_carlo(D2, n=4, spread=0.1, seed=7, duration_s=2.0, record=True, **BLOCKS)
    co = b.coefficients
    for i in range(4):
        # the same scenario, alone, through simulate's engine with those coefficients
        one = monte_carlo(
            D2, duration_s=2.0, coefficients={k: v[i : i + 1] for k, v in co.items()}, **BLOCKS
        )
        np.testing.assert_allclose(one.x[0], b.x[i], atol=1e-12)
        m = step_metrics(b.time, b.x[i], 0.05, b.control[i])
        assert b.metrics["overshoot_pct"][i] == pytest.approx(m.overshoot_pct, abs=1e-9)
        assert b.metrics["settling_time_s"][i] == pytest.approx(m.settling_time_s)
    nominal = simulate(D2, duration_s=2.0, **BLOCKS)
    zero = monte_carlo(D2, n=2, spread=0.0, duration_s=2.0, **BLOCKS)
    np.testing.assert_allclose(zero.x[1], nominal.x, atol=1e-12)


def test_per_scenario_gains_and_overrides():
    Ks = np.vstack([D2.K, D2.K * [1, 1, 1.2, 1], D2.K * [0.9, 1, 1, 1]])
    b = monte_carlo(
        Ks,
        n=3,
        spread=0.0,
        duration_s=2.0,
        nonlinear=True,
        overrides={"deadzone_V": np.array([0.0, 0.1, 0.2])},
    )
    for i in range(3):
        one = simulate(
            Ks[i], Ks[i, 0], duration_s=2.0, nonlinear=True, deadzone_V=[0.0, 0.1, 0.2][i]
        )
        np.testing.assert_allclose(b.x[i], one.x, atol=1e-12)


def test_summary_and_instability():
    b = monte_carlo(D2, n=40, spread=0.1, seed=1, duration_s=4.0, nonlinear=True, saturation_V=12.0)
    s = b.summary()
    assert set(s) >= {
        "n",
        "settled_fraction",
        "fell_fraction",
        "overshoot_pct",
        "settling_time_s",
        "peak_control_V",
    }
    assert s["n"] == 40 and s["settled_fraction"] == 1.0 and s["fell_fraction"] == 0.0
    assert s["overshoot_pct"]["p5"] <= s["overshoot_pct"]["p50"] <= s["overshoot_pct"]["p95"]
    slow = monte_carlo(
        D2, n=20, spread=0.1, seed=1, rate_hz=10, duration_s=15.0, nonlinear=True, saturation_V=12.0
    )
    assert slow.summary()["fell_fraction"] == 1.0 and slow.summary()["settled_fraction"] == 0.0
    assert np.all(np.isnan(slow.metrics["overshoot_pct"]))


# --- bad input: NaN, infinity and the memory budget ------------------------------------------

NAN = float("nan")


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"Nbar": NAN}, "Nbar"),
        ({"x0": [NAN, 0, 0, 0]}, "x0"),
        ({"x0": [0, 0, 0]}, "x0"),
        ({"seed": -1}, "seed"),
        ({"spread": NAN}, "spread"),
        ({"n": 2.0}, "n"),
        ({"substep_s": float("inf")}, "substep_s"),
        ({"overrides": {"deadzone_V": np.array([0.1, NAN, 0.1])}}, r"overrides\['deadzone_V'\]"),
        ({"coefficients": dict(plant_coefficients(), a=NAN)}, r"coeffs\['a'\]"),
    ],
)
def test_monte_carlo_refuses_non_finite_and_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}(?!\w).*allowed"):
        monte_carlo(D2, **{"n": 3, "duration_s": 0.5, **kwargs})


def test_monte_carlo_refuses_a_batch_beyond_the_budget_before_allocating(monkeypatch):
    import time
    import tracemalloc

    monkeypatch.delenv("BBLAB_MEMORY_BUDGET", raising=False)
    _no_compiler_running()
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        # x and u alone: 1e9 x 501 samples x 16 B = 8 TB
        with pytest.raises(ValueError, match=r"needs about .* TiB.*memory budget of 2 GiB"):
            monte_carlo(D2, n=10**9)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50 * 2**20 and time.perf_counter() - t0 < 10
    with pytest.raises(ValueError, match="memory budget of 1 MiB"):
        monte_carlo(D2, n=1000, duration_s=1.0, memory_budget=2**20)


def test_run_loop_enforces_the_budget():
    from bblab.simulate import run_loop
    from bblab.simulate.blocks import Blocks

    with pytest.raises(ValueError, match="memory budget"):
        run_loop(
            D2.K,
            D2.Nbar,
            coeffs=plant_coefficients(),
            blocks=Blocks(),
            rate_hz=100,
            n_samples=10**12,
            reference=np.zeros(1),
            x0=np.zeros(4),
            rng=None,
        )


@pytest.mark.parametrize("record, blocks", [(False, {}), (True, BLOCKS)])
def test_memory_estimate_bounds_the_measured_peak(record, blocks):
    """The estimate the budget uses is above what tracemalloc measures, but not far above."""
    import tracemalloc

    from bblab.simulate.engine import estimate_bytes

    monte_carlo(D2, n=5, duration_s=0.1, record=record, **blocks)  # warm caches
    _no_compiler_running()
    tracemalloc.start()
    try:
        monte_carlo(D2, n=300, duration_s=2.0, record=record, **blocks)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    est = estimate_bytes(300, 201, record)
    assert peak <= est <= 3 * peak


def test_parse_size():
    from bblab.simulate.engine import memory_budget, parse_size

    assert parse_size("2GiB") == parse_size("2G") == 2 * 1024**3
    assert parse_size("1.5k") == 1536 and parse_size(1e6) == 10**6
    for bad in ("lots", "-1G", "0", "nan", "infG", "2 PB"):
        with pytest.raises(ValueError, match="memory budget = .* allowed: a finite size"):
            parse_size(bad)
    assert memory_budget("3M") == 3 * 2**20


def _no_compiler_running():
    """Before a tracemalloc measurement: the kernel compiled, not compiling in the background
    (numba's compiler allocates ~100 MiB of traced memory)."""
    from bblab.simulate import kernel

    kernel.compiled()
