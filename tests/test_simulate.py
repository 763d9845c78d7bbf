"""Tests for bblab.simulate, bblab.blocks and bblab.result.

Independent references: python-control's ZOH discretisation and forced_response, scipy's
solve_ivp and expm, closed-form friction and backlash cases, docs/report-claims.md's
nonlinear check (3.65 % at 100 Hz) and sampling claims (10 Hz unstable, 100 Hz stable).
"""

import control
import matplotlib
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from bblab import design, model
from bblab.simulate import Plant, plant_coefficients, simulate
from bblab.simulate.blocks import Backlash, Blocks, DiscreteController, Friction, pwm_quantize
from bblab.simulate.result import CSV_COLUMNS, SimResult
from bblab.simulate.sensors import Ping, TiltSensor

matplotlib.use("Agg")

SYS = model.linear()
D2 = design.place(SYS, [-6 + 6j, -6 - 6j, -20, -60])
D1 = design.place(SYS, [-5 + 5j, -5 - 5j, -20, -60])


def _zoh_reference(K, Nbar, rate, N, r=0.05):
    sd = control.c2d(SYS, 1 / rate)
    cl = control.ss(sd.A - sd.B @ K[None], sd.B * Nbar, np.eye(4), 0, 1 / rate)
    return control.forced_response(cl, np.arange(N) / rate, np.full(N, r)).outputs.T


@pytest.mark.parametrize("method", ["exact", "loop", "auto"])
def test_ideal_linear_equals_zoh_solution(method):
    res = simulate(D2, duration_s=3.0, method=method)
    ref = _zoh_reference(D2.K, D2.Nbar, 100, res.time.size)
    assert np.max(np.abs(res.states - ref)) < 1e-9
    u_ref = D2.Nbar * 0.05 - ref @ D2.K
    assert np.max(np.abs(res.control - u_ref)) < 1e-9


@pytest.mark.parametrize(
    "opts",
    [
        {"velocity": "difference"},
        {"velocity": "difference", "alpha": 0.5},
        {"delay": True},
        {"velocity": "observer"},
        {"integral_gain": 20.0},
    ],
)
def test_exact_and_loop_agree_for_linear_controller_options(opts):
    a = simulate(D2, duration_s=2.0, method="exact", **opts)
    b = simulate(D2, duration_s=2.0, method="loop", **opts)
    assert np.max(np.abs(a.states - b.states)) < 1e-9
    assert np.max(np.abs(a.control - b.control)) < 1e-9


def test_delay_shifts_the_control():
    r = simulate(D2, duration_s=1.0, delay=True)
    assert r.control[0] == 0.0
    assert r.control[1] == pytest.approx(D2.Nbar * 0.05)


def test_nonlinear_check_of_report_claims():
    """sin θ only (no x·θ̇²), ±12 V clip, 100 Hz ZOH, 1 ms RK4 substeps: OS 3.65 %, x → 0.05000 m, u peaks 0.75 V."""
    r = simulate(D2, duration_s=3.0, nonlinear=True, centripetal=False, saturation_V=12.0)
    m = r.metrics
    assert m.overshoot_pct == pytest.approx(3.65, abs=0.1)
    assert m.final_value == pytest.approx(0.05, abs=5e-6)
    # 0.75 V is the continuous-time peak; sampled at 100 Hz the held voltage peaks at 0.74 V
    assert m.peak_control_V == pytest.approx(0.75, abs=0.015)
    assert np.max(np.abs(r.control)) < 12.0  # the clip never engages
    # the linear plant at 100 Hz, for contrast: the ZOH solution's own overshoot
    lin = simulate(D2, duration_s=3.0).metrics
    ref = _zoh_reference(D2.K, D2.Nbar, 100, 301)[:, 0]
    assert lin.overshoot_pct == pytest.approx(
        control.step_info(ref, np.arange(301) / 100)["Overshoot"], abs=1e-9
    )


@pytest.mark.parametrize("velocity", ["true", "difference"])
def test_10hz_diverges_100hz_settles(velocity):
    slow = simulate(
        D2, rate_hz=10, duration_s=15.0, velocity=velocity, nonlinear=True, saturation_V=12.0
    )
    assert slow.fell
    assert slow.events[0][1] == "off_beam"
    assert abs(slow.x[-1]) > 0.5
    fast = simulate(
        D2, rate_hz=100, duration_s=4.0, velocity=velocity, nonlinear=True, saturation_V=12.0
    )
    assert not fast.fell and fast.metrics.settled


def test_10hz_linear_growth_matches_spectral_radius():
    r = simulate(
        D2, rate_hz=10, duration_s=20.0, reference=0.0, x0=[1e-4, 0, 0, 0], beam_ends=False
    )
    env = np.max(np.abs(r.x[-30:])) / np.max(np.abs(r.x[-60:-30]))
    assert env ** (1 / 30) == pytest.approx(1.056, abs=0.01)


def test_plant_linear_step_is_expm():
    p = Plant(nonlinear=False)
    x0 = np.array([0.01, 0.02, 0.003, -0.1])
    p.reset(x0)
    s = p.step(0.4, 0.01)
    M = np.zeros((5, 5))
    M[:4, :4] = SYS.A
    M[:4, 4] = SYS.B[:, 0]
    E = scipy.linalg.expm(M * 0.01)
    np.testing.assert_allclose(s, E[:4, :4] @ x0 + E[:4, 4] * 0.4, rtol=1e-12, atol=1e-15)


def test_plant_nonlinear_matches_solve_ivp():
    co = plant_coefficients()
    x0 = [0.02, -0.05, 0.05, 1.0]

    def f(t, s):
        x, v, th, om = s
        return [v, co["a"] * np.sin(th) + co["c"] * x * om**2, om, -co["p"] * om + co["b"] * 0.002]

    ref = scipy.integrate.solve_ivp(f, (0, 0.2), x0, method="DOP853", rtol=1e-12, atol=1e-14).y[
        :, -1
    ]
    for kw in ({}, {"friction": Friction(0.0)}):  # scalar path and vectorised path
        p = Plant(**kw)
        p.reset(x0)
        for _ in range(20):
            s = p.step(0.002, 0.01)
        np.testing.assert_allclose(s, ref, rtol=1e-7, atol=1e-9)
    assert p.time == pytest.approx(0.2)


def test_plant_off_beam():
    p = Plant()
    p.reset([0.49, 0.5, 0.0, 0.0])
    for _ in range(5):
        s = p.step(0.0, 0.01)
    assert p.off_beam
    assert s[1] == 0.0 and s[0] > 0.5


def test_coulomb_friction_stops_the_spool():
    """v0 = 0.1 m/s on a level beam, 0.05 m/s² Coulomb: stops after 2 s, 0.1 m further."""
    p = Plant(friction=Friction(0.05))
    p.reset([0.0, 0.1, 0.0, 0.0])
    for _ in range(300):
        s = p.step(0.0, 0.01)
    assert s[1] == 0.0
    assert s[0] == pytest.approx(0.1**2 / (2 * 0.05), abs=2e-4)


def test_stiction_holds_below_breakaway():
    a = plant_coefficients()["a"]
    f = Friction(0.05, 0.1)
    held = Plant(friction=f)
    held.reset([0.0, 0.0, 0.9 * f.breakaway_angle(a), 0.0])
    rolls = Plant(friction=f)
    rolls.reset([0.0, 0.0, 1.1 * f.breakaway_angle(a), 0.0])
    for _ in range(50):
        sh = held.step(0.0, 0.01)
        sr = rolls.step(0.0, 0.01)
    assert sh[0] == 0.0 and sh[1] == 0.0
    # once rolling, kinetic friction: x = (a sin θ − μc) t²/2
    expected = (a * np.sin(1.1 * f.breakaway_angle(a)) - 0.05) * 0.5**2 / 2
    assert sr[0] == pytest.approx(expected, rel=1e-3)


def test_backlash_dead_band():
    p = Plant(nonlinear=False, backlash=Backlash(0.02))
    p.reset()
    beam, motor = [], []
    for _ in range(60):
        s = p.step(0.05, 0.01)
        beam.append(s[2])
        motor.append(p.motor_angle)
    beam, motor = np.array(beam), np.array(motor)
    inside = motor <= 0.01
    assert inside.any() and (~inside).any()
    assert np.all(beam[inside] == 0.0)
    np.testing.assert_allclose(beam[~inside], motor[~inside] - 0.01, atol=1e-15)


def test_actuator_and_sensor_blocks():
    big = simulate(D2.K * 40, duration_s=1.0, saturation_V=12.0, nonlinear=True, beam_ends=False)
    assert np.max(np.abs(big.control)) == pytest.approx(12.0)
    pw = simulate(D2, duration_s=1.0, pwm=True)
    counts = pw.control * 255 / 12
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert pw.meta["method"] == "loop"
    dz = simulate(D2, duration_s=1.0, deadzone_V=0.3)
    cmd = dz.measured["u_cmd_V"]
    np.testing.assert_allclose(
        dz.control, np.sign(cmd) * np.maximum(np.abs(cmd) - 0.3, 0), atol=1e-15
    )
    ts = TiltSensor(adc_bits=8)
    tilt = simulate(D2, duration_s=1.0, tilt=ts, ping=Ping())
    np.testing.assert_allclose(
        tilt.measured["theta_meas_rad"], ts.angle(tilt.measured["tilt_counts"])
    )
    assert np.all(tilt.measured["echo_us"] == np.round(tilt.measured["echo_us"]))
    np.testing.assert_allclose(tilt.measured["x_meas_m"], Ping().position(tilt.measured["echo_us"]))
    np.testing.assert_allclose(pwm_quantize(0.75), 16 * 12 / 255)


def test_ping_out_of_range_holds_last_reading():
    # start 1 cm from the sensor (under its 2 cm minimum): no echo, the reading is held
    r = simulate(D2, duration_s=0.5, reference=-0.4, x0=[-0.495, 0, 0, 0], ping=Ping())
    assert r.measured["echo_us"][0] == 0
    assert r.measured["x_meas_m"][0] == pytest.approx(-0.495)


def test_noise_is_seeded():
    a = simulate(D2, duration_s=1.0, noise_x_m=1e-3, noise_theta_rad=1e-3, seed=4)
    b = simulate(D2, duration_s=1.0, noise_x_m=1e-3, noise_theta_rad=1e-3, seed=4)
    c = simulate(D2, duration_s=1.0, noise_x_m=1e-3, noise_theta_rad=1e-3, seed=5)
    np.testing.assert_array_equal(a.states, b.states)
    assert np.max(np.abs(a.states - c.states)) > 0
    resid = a.measured["x_meas_m"] - a.x
    assert np.std(resid) == pytest.approx(1e-3, rel=0.2)


def test_reference_profiles():
    prof = simulate(D2, duration_s=2.0, reference=lambda t: 0.05 * (t >= 0.5))
    assert prof.reference[0] == 0 and prof.reference[-1] == 0.05
    assert np.all(prof.x[:50] == 0)
    arr = simulate(D2, duration_s=2.0, reference=prof.reference)
    np.testing.assert_array_equal(arr.states, prof.states)
    with pytest.raises(ValueError, match="reference has 3 samples"):
        simulate(D2, duration_s=2.0, reference=[0, 1, 2])


def test_bad_inputs():
    with pytest.raises(ValueError, match="K ="):
        simulate([1, 2, 3])
    with pytest.raises(ValueError, match="rate_hz"):
        simulate(D2, rate_hz=0)
    with pytest.raises(ValueError, match="unknown block option"):
        simulate(D2, turbo=True)
    with pytest.raises(ValueError, match="velocity"):
        simulate(D2, velocity="psychic")
    with pytest.raises(ValueError, match="exact"):
        simulate(D2, method="exact", pwm=True)
    with pytest.raises(ValueError, match="friction.static_m_s2"):
        Friction(0.1, 0.05)
    with pytest.raises(ValueError, match="dt_s"):
        Plant().step(0.0, -0.01)


def test_discrete_controller_matches_the_engine():
    """The firmware port driving Plant one period at a time = simulate's loop with the same blocks."""
    blocks = {
        "nonlinear": True,
        "velocity": "difference",
        "alpha": 0.5,
        "saturation_V": 12.0,
        "pwm": True,
    }
    sim = simulate(D2, duration_s=2.0, reference=0.05, **blocks)
    ctrl = DiscreteController(D2.K, D2.Nbar, rate_hz=100, alpha=0.5, v_limit=12.0, pwm=True)
    plant = Plant(nonlinear=True)
    plant.reset()
    xs, us = [], []
    for _ in range(sim.time.size):
        s = plant.state
        u = ctrl.step(s[0], s[2], 0.05)
        xs.append(s[0])
        us.append(u)
        plant.step(u, 0.01)
    np.testing.assert_allclose(xs, sim.x, atol=1e-10)
    np.testing.assert_allclose(us, sim.control, atol=1e-12)
    assert ctrl.counts == round(us[-1] * 255 / 12)


def test_result_csv_roundtrip_and_plot(tmp_path):
    r = simulate(D2, duration_s=1.0, nonlinear=True, tilt=TiltSensor(), ping=Ping(), pwm=True)
    path = r.to_csv(tmp_path / "run.csv")
    header = next(line for line in path.read_text().splitlines() if not line.startswith("#")).split(
        ","
    )
    assert tuple(header[:7]) == CSV_COLUMNS
    back = SimResult.from_csv(path)
    np.testing.assert_array_equal(back.states, r.states)
    np.testing.assert_array_equal(back.control, r.control)
    assert back.measured.keys() == r.measured.keys()
    assert back.meta["rate_hz"] == 100.0
    assert back.metrics.overshoot_pct == pytest.approx(r.metrics.overshoot_pct)
    fell = simulate(D2, rate_hz=10, duration_s=15.0)
    back2 = SimResult.from_csv(fell.to_csv(tmp_path / "fell.csv"))
    assert back2.events == fell.events and back2.fell
    axes = r.plot()
    assert len(axes) == 2
    built = SimResult.from_arrays(
        r.time, r.states, r.control, 0.05, {"x_meas_m": r.measured["x_meas_m"]}
    )
    assert built.metrics.settling_time_s == pytest.approx(r.metrics.settling_time_s)
    assert "SimResult(" in repr(r)


def test_single_linear_step_metrics_agree_with_step_info():
    r = simulate(D1, duration_s=3.0)
    info = control.step_info(r.x, r.time)
    assert r.metrics.overshoot_pct == pytest.approx(info["Overshoot"])
    assert r.metrics.settling_time_s == pytest.approx(info["SettlingTime"])
    assert Blocks().ideal and not Blocks(nonlinear=True).ideal


# --- `bblab simulate` (bblab/cli/simulate.py) ------------------------------------------------


def _cli_json(capsys, *argv):
    from bblab.cli import main

    rc = main(list(argv))
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    import json

    return json.loads(captured.out)


def test_cli_simulate_single_run(capsys, tmp_path):
    d = _cli_json(capsys, "simulate", "--json", "--csv", str(tmp_path / "r.csv"))
    assert d["metrics"]["overshoot_pct"] == pytest.approx(simulate(D2).metrics.overshoot_pct)
    assert SimResult.from_csv(tmp_path / "r.csv").time.size == d["samples"] == 301
    slow = _cli_json(
        capsys,
        "simulate",
        "--rate",
        "10",
        "--duration",
        "15",
        "--nonlinear",
        "--saturation",
        "--json",
    )
    assert slow["fell"] and slow["events"][0][1] == "off_beam"
    blocks = _cli_json(
        capsys,
        "simulate",
        "--nonlinear",
        "--saturation",
        "12",
        "--pwm",
        "--deadzone",
        "0.1",
        "--tilt-bits",
        "8",
        "--ping",
        "--velocity",
        "difference",
        "--alpha",
        "0.5",
        "--coulomb",
        "0.02",
        "--static",
        "0.04",
        "--backlash-deg",
        "1",
        "--delay",
        "--noise-x",
        "1e-4",
        "--json",
    )
    assert blocks["method"] == "loop" and not blocks["fell"]
    exp = _cli_json(capsys, "simulate", "--experiment", "--json")
    assert exp["metrics"]["overshoot_pct"] == pytest.approx(38.3, abs=0.1)


def test_cli_simulate_batch(capsys):
    argv = (
        "simulate",
        "--nonlinear",
        "--saturation",
        "--pwm",
        "--coulomb",
        "0.01",
        "--batch",
        "20",
        "--spread",
        "0.1",
        "--seed",
        "3",
        "--duration",
        "3",
    )
    s = _cli_json(capsys, *argv)
    assert s["n"] == 20 and s["seed"] == 3 and s["spread"] == 0.1
    assert 0.0 <= s["settled_fraction"] <= 1.0
    for key in ("overshoot_pct", "settling_time_s", "peak_control_V"):
        assert set(s[key]) == {"p5", "p50", "p95"}
    again = _cli_json(capsys, *argv)
    assert again == s


def test_cli_simulate_bad_input(capsys):
    from bblab.cli import main

    assert main(["simulate", "--K", "1,2,3"]) == 2
    assert "exactly 4" in capsys.readouterr().err
    assert main(["simulate", "--alpha", "1.5", "--velocity", "difference"]) == 2
    assert "alpha" in capsys.readouterr().err
    assert main(["simulate", "--batch", "5", "--spread", "2"]) == 2
    assert "spread" in capsys.readouterr().err


# --- bad input to the library: NaN, infinity, the memory budget, a failed CSV ----------------

NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"Nbar": NAN}, "Nbar"),
        ({"Nbar": INF}, "Nbar"),
        ({"x0": [NAN, 0, 0, 0]}, "x0"),
        ({"x0": [0, 0, INF, 0]}, "x0"),
        ({"x0": [0, 0, 0]}, "x0"),
        ({"reference": INF}, "reference"),
        ({"reference": NAN}, "reference"),
        ({"rate_hz": INF}, "rate_hz"),
        ({"rate_hz": NAN}, "rate_hz"),
        ({"duration_s": NAN}, "duration_s"),
        ({"duration_s": 1e-4}, "duration_s"),  # shorter than one sample period
        ({"substep_s": NAN}, "substep_s"),  # refused even where the exact method ignores it
        ({"substep_s": 0.0}, "substep_s"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"integral_gain": INF}, "integral_gain"),
        ({"saturation_V": INF}, "saturation_V"),
        ({"beam_half_length_m": INF}, "beam_half_length_m"),
    ],
)
def test_simulate_refuses_non_finite_and_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}(?!\w).*allowed"):
        simulate(D2, **kwargs)


def test_simulate_refuses_non_finite_gains():
    with pytest.raises(ValueError, match=r"^K = \[nan.*allowed: 4 finite gains"):
        simulate([NAN, 1, 1, 1])


def test_simulate_memory_budget(monkeypatch):
    monkeypatch.delenv("BBLAB_MEMORY_BUDGET", raising=False)
    # 1e308 s at 100 Hz: the sample count overflows a double; refused, not OverflowError
    with pytest.raises(ValueError, match="unbounded memory.*memory budget of 2 GiB"):
        simulate(D2, duration_s=1e308)
    # 3 s at 100 Hz keeps at least 301 samples x 5 signals x 8 B = 12 kB
    with pytest.raises(ValueError, match="memory budget of 1 KiB.*BBLAB_MEMORY_BUDGET"):
        simulate(D2, memory_budget="1K")
    monkeypatch.setenv("BBLAB_MEMORY_BUDGET", "1K")
    with pytest.raises(ValueError, match="memory budget of 1 KiB"):
        simulate(D2)
    assert simulate(D2, memory_budget="1M").time.size == 301


def test_to_csv_failure_names_the_path_and_leaves_nothing(tmp_path, monkeypatch):
    import errno
    import os

    r = simulate(D2, duration_s=0.5)
    target = tmp_path / "missing" / "r.csv"
    with pytest.raises(FileNotFoundError) as e:
        r.to_csv(target)
    assert e.value.filename == str(target) and e.value.errno == errno.ENOENT

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)  # the disk fills up as the data is flushed
    target = tmp_path / "r.csv"
    with pytest.raises(OSError) as e:
        r.to_csv(target)
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(target)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    r.to_csv(target)
    assert SimResult.from_csv(target).time.size == r.time.size == 51
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_memory_estimate_bounds_the_measured_peak_of_one_run():
    import tracemalloc

    from bblab.simulate.engine import estimate_bytes

    # the exact method, and the general engine with every optional signal recorded
    blocks = {"ping": Ping(), "tilt": TiltSensor(adc_bits=10), "velocity": "difference"}
    simulate(D2, duration_s=0.1, **blocks)  # warm caches
    _no_compiler_running()
    for kw in ({}, blocks):
        tracemalloc.start()
        try:
            assert simulate(D2, duration_s=10.0, **kw).metrics is not None
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak <= estimate_bytes(1, 1001, record=True) <= 3 * peak


def _no_compiler_running():
    """Before a tracemalloc measurement: the kernel compiled, not compiling in the background
    (numba's compiler allocates ~100 MiB of traced memory)."""
    from bblab.simulate import kernel

    kernel.compiled()
