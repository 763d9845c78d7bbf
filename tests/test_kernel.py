"""The compiled kernel (bblab.simulate.kernel) against the numpy engine, the engine as it was
before the kernel (tests/data/engine_reference.npz, from commit 9e5e629) and an independent
scipy ``solve_ivp`` of the same sampled loop.

Every comparison runs both backends: the compiled kernel (numba) and the numpy engine that
students without numba get (``BBLAB_NUMBA=0``).
"""

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate

from bblab.simulate import Plant, kernel, plant_coefficients, simulate
from bblab.simulate.batch import monte_carlo, sample_coefficients
from bblab.simulate.blocks import Friction, pwm_quantize

sys.path.insert(0, str(Path(__file__).parent / "data"))
import make_engine_reference as ref  # noqa: E402

REFERENCE = np.load(Path(__file__).parent / "data" / "engine_reference.npz")
D2 = ref.D2
BACKENDS = ["compiled", "numpy"]

HAVE_NUMBA = importlib.util.find_spec("numba") is not None
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")


@pytest.fixture(params=BACKENDS)
def backend(request, monkeypatch):
    if request.param == "compiled":
        if not HAVE_NUMBA or kernel.compiled() is None:
            pytest.skip("numba is not installed")
        monkeypatch.delenv(kernel.ENV, raising=False)
    else:
        monkeypatch.setenv(kernel.ENV, "0")
    return request.param


@pytest.mark.parametrize("name", sorted(ref.CASES))
def test_single_runs_equal_the_engine_before_the_kernel(name, backend):
    r = simulate(D2, **{"duration_s": 5.0, **ref.CASES[name]})
    old = REFERENCE[f"{name}/states"]
    assert r.states.shape == old.shape
    assert np.max(np.abs(r.x - old[:, 0])) <= 1e-9  # m
    np.testing.assert_allclose(r.states, old, rtol=0, atol=1e-8)
    np.testing.assert_allclose(r.control, REFERENCE[f"{name}/control"], rtol=0, atol=1e-9)
    for k, v in r.measured.items():
        np.testing.assert_allclose(v, REFERENCE[f"{name}/measured/{k}"], rtol=0, atol=1e-9)
    assert r.meta["method"] == "loop"


def test_batch_equals_the_engine_before_the_kernel(backend):
    b = monte_carlo(D2, record=True, **ref.BATCH)
    assert np.max(np.abs(b.x - REFERENCE["batch/x"])) <= 1e-9
    np.testing.assert_array_equal(b.fell, REFERENCE["batch/fell"])
    np.testing.assert_allclose(b.control, REFERENCE["batch/control"], rtol=0, atol=1e-9)
    for k, v in b.metrics.items():
        old = REFERENCE[f"batch/metrics/{k}"]
        np.testing.assert_allclose(v, old, rtol=0, atol=1e-9, equal_nan=True, err_msg=k)


def test_batch_with_falls_equals_the_engine_before_the_kernel(backend):
    """x of a fallen spool is held where it fell, in the old batch and now."""
    b = monte_carlo(D2, **ref.BATCH_FALLS)
    fell = REFERENCE["batch_falls/fell"]
    assert 0 < fell.sum() < fell.size
    np.testing.assert_array_equal(b.fell, fell)
    assert np.max(np.abs(b.x - REFERENCE["batch_falls/x"])) <= 1e-9


@pytest.mark.parametrize("name", sorted(ref.PLANT))
def test_plant_steps_equal_the_plant_before_the_kernel(name, backend):
    np.testing.assert_allclose(ref.plant_run(ref.PLANT[name]), REFERENCE[f"plant/{name}"],
                               rtol=0, atol=1e-12)


def test_a_fallen_run_in_a_batch_is_the_run_alone(backend):
    """A spool that leaves the beam ends its run, whatever the other scenarios do."""
    Ks = np.vstack([D2.K, D2.K * [1, 1, 0.2, 1]])  # the second one falls
    b = monte_carlo(Ks, Ks[:, 0], n=2, spread=0.0, duration_s=4.0, nonlinear=True,
                    saturation_V=12.0, record=True)
    assert list(b.fell) == [False, True]
    alone = simulate(Ks[1], Ks[1, 0], duration_s=4.0, nonlinear=True, saturation_V=12.0)
    f = alone.time.size - 1  # simulate stops at the fall
    np.testing.assert_allclose(b.x[1, : f + 1], alone.x, atol=1e-12)
    assert np.all(b.x[1, f:] == b.x[1, f]) and np.all(b.control[1, f:] == 0.0)
    assert b.metrics["peak_control_V"][1] == pytest.approx(np.max(np.abs(alone.control)))


@needs_numba
def test_threads_and_backends_agree_on_a_large_batch(monkeypatch):
    opts = dict(n=200, spread=0.1, seed=2, duration_s=2.0, nonlinear=True, saturation_V=12.0,
                pwm=True, friction=Friction(0.01))
    assert kernel.threads(200) >= 1 and kernel.threads(10) == 1
    fast = monte_carlo(D2, **opts)
    monkeypatch.setenv(kernel.ENV, "0")
    slow = monte_carlo(D2, **opts)
    np.testing.assert_allclose(fast.x, slow.x, rtol=0, atol=1e-12)
    for k in fast.metrics:
        np.testing.assert_allclose(fast.metrics[k], slow.metrics[k], equal_nan=True, err_msg=k)
    assert fast.control is None  # only x is kept without record


# --- independent: scipy solve_ivp of the same sampled loop ------------------------------------


def _sampled_loop_ivp(K, Nbar, co, duration_s, rate_hz, saturation_V=None, pwm=False, r=0.05):
    """The sampled-data loop by hand: u held over each period, the plant by DOP853 (1e-12)."""
    a, c, p, b = co["a"], co["c"], co["p"], co["b"]
    T = 1.0 / rate_hz
    N = round(duration_s * rate_hz) + 1
    s = np.zeros(4)
    xs, us = np.empty(N), np.empty(N)
    for k in range(N):
        xs[k] = s[0]
        u = Nbar * r - float(np.dot(K, s))
        if saturation_V is not None:
            u = min(max(u, -saturation_V), saturation_V)
        if pwm:
            u = float(pwm_quantize(u))
        us[k] = u

        def f(t, y, u=u):
            x, v, th, om = y
            return [v, a * math.sin(th) + c * x * om * om, om, -p * om + b * u]

        if k < N - 1:
            s = scipy.integrate.solve_ivp(f, (0.0, T), s, method="DOP853", rtol=1e-12,
                                          atol=1e-14).y[:, -1]
    return xs, us


def test_one_run_equals_solve_ivp_of_the_sampled_loop(backend):
    co = plant_coefficients()
    xs, us = _sampled_loop_ivp(D2.K, D2.Nbar, co, 3.0, 100.0, saturation_V=12.0, pwm=True)
    r = simulate(D2, duration_s=3.0, nonlinear=True, saturation_V=12.0, pwm=True)
    # 1 ms RK4 substeps against DOP853 at 1e-12: the same PWM counts; x within 1e-8 m (RK4's
    # own truncation error, 3.9e-9 m after 3 s, since with PWM the held count does not
    # correct it) and within 1e-10 m with 0.25 ms substeps (the error goes as h^4)
    np.testing.assert_array_equal(r.control, us)
    assert np.max(np.abs(r.x - xs)) <= 1e-8
    fine = simulate(D2, duration_s=3.0, nonlinear=True, saturation_V=12.0, pwm=True,
                    substep_s=2.5e-4)
    np.testing.assert_array_equal(fine.control, us)
    assert np.max(np.abs(fine.x - xs)) <= 1e-10


def test_batch_scenarios_equal_solve_ivp_of_the_sampled_loop(backend):
    co = sample_coefficients(64, 0.1, seed=5)
    b = monte_carlo(D2, coefficients=co, duration_s=2.0, nonlinear=True, saturation_V=12.0,
                    record=True)
    for i in (0, 17, 63):
        xs, us = _sampled_loop_ivp(D2.K, D2.Nbar, {k: float(v[i]) for k, v in co.items()},
                                   2.0, 100.0, saturation_V=12.0)
        assert np.max(np.abs(b.x[i] - xs)) <= 1e-9
        np.testing.assert_allclose(b.control[i], us, atol=1e-7)


# --- the fallback without numba -----------------------------------------------------------------


def test_without_numba_the_numpy_engine_runs():
    """numba made unimportable in a fresh interpreter: the kernel is off, simulate still works."""
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "from bblab import design, model\n"
        "from bblab.simulate import kernel, simulate, Plant\n"
        "from bblab.simulate.batch import monte_carlo\n"
        "assert not kernel.enabled() and kernel.compiled() is None\n"
        "d = design.place(model.linear(), [-6+6j, -6-6j, -20, -60])\n"
        "r = simulate(d, duration_s=2.0, nonlinear=True, saturation_V=12.0, pwm=True)\n"
        "b = monte_carlo(d, n=8, duration_s=2.0, nonlinear=True)\n"
        "p = Plant(); p.reset([0, 0, 0.01, 0]); p.step(0.1, 0.01)\n"
        "print(round(r.metrics.overshoot_pct, 3), b.summary()['settled_fraction'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=Path(__file__).parent.parent)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[1] == "1.0"


def test_the_environment_switch_selects_the_numpy_engine(monkeypatch):
    calls = []
    monkeypatch.setattr(kernel, "run", lambda *a, **k: calls.append(1))
    monkeypatch.setenv(kernel.ENV, "0")
    assert not kernel.enabled()
    r = simulate(D2, duration_s=1.0, nonlinear=True)
    assert calls == [] and r.time.size == 101
    assert Plant().step(0.1, 0.01).shape == (4,)


@needs_numba
def test_the_compiled_kernel_runs_by_default(monkeypatch):
    monkeypatch.delenv(kernel.ENV, raising=False)
    kernel.compiled()  # this process on the kernel (a cold cache would start on numpy)
    calls = []
    real = kernel.run
    monkeypatch.setattr(kernel, "run", lambda *a, **k: (calls.append(1), real(*a, **k)))
    simulate(D2, duration_s=1.0, nonlinear=True)
    assert calls == [1]


@needs_numba
def test_a_run_cut_into_many_kernel_calls_is_the_same_run(monkeypatch):
    """The kernel's state (plant, filters, estimator, integrator, held PING reading) carries
    over between calls: a batch cut into 7-sample calls equals it in one call."""
    from bblab.simulate import engine

    monkeypatch.delenv(kernel.ENV, raising=False)
    opts = dict(n=6, spread=0.1, seed=3, duration_s=2.0, record=True,
                **{k: v for k, v in ref.CASES["every_block"].items() if k != "seed"})
    whole = monte_carlo(D2, **opts)
    monkeypatch.setattr(engine, "_SCENARIO_SAMPLES_PER_CALL", 6 * 7)
    monkeypatch.setattr(engine, "_NOISE_BLOCK", 7)
    cut = monte_carlo(D2, **opts)
    np.testing.assert_array_equal(cut.x, whole.x)
    np.testing.assert_array_equal(cut.control, whole.control)
    for k, v in whole.measured.items():
        np.testing.assert_array_equal(cut.measured[k], v, err_msg=k)
    obs = monte_carlo(D2, n=4, duration_s=2.0, nonlinear=True, velocity="observer",
                      integral_gain=5.0, noise_x_m=1e-4, record=True)
    monkeypatch.setattr(engine, "_SCENARIO_SAMPLES_PER_CALL", 4 * 64)
    np.testing.assert_array_equal(
        monte_carlo(D2, n=4, duration_s=2.0, nonlinear=True, velocity="observer",
                    integral_gain=5.0, noise_x_m=1e-4, record=True).x, obs.x)


def test_the_kernels_sine_series_is_sin_to_an_ulp():
    x = np.random.default_rng(0).uniform(-kernel._SIN_RANGE, kernel._SIN_RANGE, 200_000)
    t2 = x * x
    k = kernel
    s = x + x * t2 * (k._S3 + t2 * (k._S5 + t2 * (k._S7 + t2 * (k._S9 + t2 * (
        k._S11 + t2 * (k._S13 + t2 * k._S15))))))
    assert np.max(np.abs(s - np.sin(x)) / np.spacing(np.abs(np.sin(x)))) <= 1.0


@needs_numba
def test_a_fresh_interpreter_runs_numpy_while_the_kernel_compiles(tmp_path):
    """With no numba cache, a process does not wait for the compiler: it runs the numpy engine
    (all its runs, so that they repeat bit for bit) while a background thread compiles the
    kernel into the cache; warm() switches it; the next process loads the kernel at once."""
    code = (
        "import sys\n"
        "from bblab import design, model\n"
        "from bblab.simulate import kernel, simulate, Plant\n"
        "d = design.place(model.linear(), [-6+6j, -6-6j, -20, -60])\n"
        "opts = dict(duration_s=2.0, nonlinear=True, saturation_V=12.0, pwm=True)\n"
        "first = simulate(d, **opts)\n"
        "p = Plant(); p.reset([0, 0, 0.01, 0]); a = p.step(0.2, 0.01)\n"
        "print(kernel.enabled())\n"
        "if sys.argv[1] == 'warm':\n"
        "    kernel.warm()\n"
        "again = simulate(d, **opts)\n"
        "q = Plant(); q.reset([0, 0, 0.01, 0]); b = q.step(0.2, 0.01)\n"
        "import numpy as np\n"
        "print(kernel.enabled(), float(np.max(np.abs(first.x - again.x))),"
        " float(np.max(np.abs(a - b))))\n"
    )
    env = dict(__import__("os").environ, NUMBA_CACHE_DIR=str(tmp_path))
    env.pop(kernel.ENV, None)

    def run(mode):
        out = subprocess.run([sys.executable, "-c", code, mode], capture_output=True,
                             text=True, timeout=600, cwd=Path(__file__).parent.parent, env=env)
        assert out.returncode == 0, out.stderr
        return out.stdout.split()

    cold, switched, dx, ds = run("warm")
    assert cold == "False" and switched == "True"  # numpy first, the kernel after warm()
    assert float(dx) <= 1e-12 and float(ds) <= 1e-12
    cached, still, dx, ds = run("stay")  # the cache written: the kernel from the first run
    assert cached == "True" and still == "True" and float(dx) == 0.0 and float(ds) == 0.0
