"""Tests for bblab.identify and the shipped SIMULATED example log.

Truth values are pinned from the report's parameters (§II, report-claims.md):
τ = J_sys·R/K_t², K_m = 1/K_t, a = m·g/(m + J/l²); sampled responses are compared with
independent computations (python-control's ZOH discretization, scipy's solve_ivp).
"""

import importlib.util
import json
import math
from pathlib import Path

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bblab import identify, model

ROOT = Path(__file__).resolve().parent.parent
LOGS = ROOT / "data" / "logs"
LOG = LOGS / "simulated-closed-loop-steps.csv"

# the report's numbers (§II)
M, J, L, G = 0.0094, 9.06e-6, 0.0146, 9.8
KT, R, JSYS = 0.0332, 25.0, 3.7994e-7
TAU = JSYS * R / KT**2          # 8.6175e-3 s
KM = 1.0 / KT                   # 30.12 rad/s per V
A_PUB = M * G / (M + J / L**2)  # 1.7748
A_COR = M * G * L**2 / J        # 2.167


def _generator():
    spec = importlib.util.spec_from_file_location("make_example_logs", LOGS / "make_example_logs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def log():
    return identify.load_log(LOG)


@pytest.fixture(scope="module")
def motor_fit(log):
    return identify.fit_motor(log)


@pytest.fixture(scope="module")
def rolling_fit(log, motor_fit):
    return identify.fit_rolling_gain(log, motor_fit)


def test_pinned_truth():
    assert TAU == pytest.approx(8.6175e-3, rel=1e-4)
    assert A_PUB == pytest.approx(1.7748, rel=1e-4)
    v = identify.true_values()
    assert v["tau_s"] == pytest.approx(TAU, rel=1e-9)
    assert v["gain_rad_per_s_per_V"] == pytest.approx(KM, rel=1e-9)
    assert v["rolling_gain"] == pytest.approx(A_PUB, rel=1e-9)


def test_log_is_labelled_simulated(log):
    assert "simulated" in LOG.name
    meta = json.loads(LOG.with_suffix(".json").read_text(encoding="utf-8"))
    assert meta["simulated"] is True and "SIMULATED" in meta["label"]
    assert "SIMULATED" in LOG.read_text(encoding="utf-8").splitlines()[0]
    assert log.simulated
    assert log.rate_hz == pytest.approx(100.0)
    assert meta["true"]["tau_s"] == pytest.approx(TAU, rel=1e-9)
    assert meta["true"]["rolling_gain"] == pytest.approx(A_PUB, rel=1e-9)
    # the run stayed on the beam and in a sane range
    assert meta["true_state_max_abs"]["x"] < 0.1
    assert np.max(np.abs(log.voltage)) < 12.0


def test_script_regenerates_the_shipped_log(log):
    cols, meta = _generator().simulate_closed_loop()
    for name, arr in zip(identify.LOG_COLUMNS,
                         (log.time, log.reference, log.voltage, log.position, log.angle)):
        np.testing.assert_allclose(cols[name], arr, atol=1e-6, err_msg=name)
    shipped = json.loads(LOG.with_suffix(".json").read_text(encoding="utf-8"))
    assert meta["seed"] == shipped["seed"]
    assert meta["controller"] == shipped["controller"]


def test_motor_response_matches_zoh_discretization():
    rng = np.random.default_rng(3)
    u = rng.normal(0.0, 0.3, 200)
    T = 0.01
    th, om = identify.motor_response(TAU, KM, u, T, theta0=0.1, omega0=-2.0)
    sys = control.c2d(control.ss([[0, 1], [0, -1 / TAU]], [[0], [KM / TAU]], np.eye(2), 0), T)
    x = np.array([0.1, -2.0])
    ref = []
    for uk in u:
        ref.append(x)
        x = sys.A @ x + sys.B[:, 0] * uk
    ref = np.array(ref)
    np.testing.assert_allclose(th, ref[:, 0], atol=1e-10)
    np.testing.assert_allclose(om, ref[:, 1], atol=1e-9)


def test_plant_response_matches_solve_ivp():
    rng = np.random.default_rng(4)
    u = 0.05 * np.repeat(rng.choice([-1.0, 1.0], 20), 5)
    T = 0.01
    f = model.nonlinear_rhs()
    y = np.array([0.01, 0.0, 0.05, 0.0])
    ref = [y]
    for uk in u[:-1]:
        y = solve_ivp(lambda t, s, uk=uk: f(s, uk), (0, T), y, rtol=1e-11, atol=1e-13).y[:, -1]
        ref.append(y)
    ref = np.array(ref).T
    # nonlinear_rhs keeps the x·θ̇² term: so must plant_response here
    got = identify.plant_response(TAU, KM, A_PUB, u, T, (0.01, 0.0, 0.05, 0.0), gravity=G,
                                  substeps=4, centripetal=True)
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-9)
    # and without it, the plain ẍ = a sin θ (solve_ivp again, the term dropped)
    y = np.array([0.01, 0.0, 0.05, 0.0])
    ref = [y]
    for uk in u[:-1]:
        y = solve_ivp(lambda t, s, uk=uk: [s[1], A_PUB * np.sin(s[2]), s[3],
                                           (KM * uk - s[3]) / TAU],
                      (0, T), y, rtol=1e-11, atol=1e-13).y[:, -1]
        ref.append(y)
    got = identify.plant_response(TAU, KM, A_PUB, u, T, (0.01, 0.0, 0.05, 0.0), substeps=4)
    np.testing.assert_allclose(got, np.array(ref).T, rtol=1e-6, atol=1e-9)


def test_motor_fit_recovers_truth_within_ci(motor_fit):
    tau, gain = motor_fit["tau"], motor_fit["gain"]
    assert motor_fit.success
    assert tau.contains(TAU) and gain.contains(KM)
    # informative, not vacuous: intervals within 2 % of the value
    assert tau.half_width < 0.02 * TAU and gain.half_width < 0.02 * KM
    assert tau.level == 0.95 and tau.unit == "s"
    assert motor_fit.motor_pole == pytest.approx(1 / TAU, rel=0.02)
    assert motor_fit.input_gain == pytest.approx(KM / TAU, rel=0.02)
    # residual noise = the 2 mrad the generator added
    assert motor_fit.noise["angle"] == pytest.approx(2.0e-3, rel=0.1)


def test_rolling_gain_fit_recovers_truth_and_rejects_corrected(rolling_fit):
    a = rolling_fit["rolling_gain"]
    assert rolling_fit.success
    assert a.contains(A_PUB)
    assert not a.contains(A_COR)      # the log tells the two variants apart
    assert a.half_width < 0.05 * A_PUB
    assert rolling_fit.noise["position"] == pytest.approx(1.0e-3, rel=0.1)
    assert rolling_fit.nuisance["segments"] == 5


def test_fit_recovers_other_parameters():
    """A log from a different plant: the fit follows the data, not the defaults."""
    p = {"gravity": G, "spool": {"mass": M, "inertia": 7.5e-6, "rolling_radius": L},
         "motor": {"torque_constant": KT, "resistance": 20.0, "system_inertia": JSYS,
                   "gear_ratio": 187.68}}
    tau_true = JSYS * 20.0 / KT**2
    a_true = M * G / (M + 7.5e-6 / L**2)
    cols, meta = _generator().simulate_closed_loop(seed=11, duration_s=6.0, params=p)
    lg = identify.RunLog(*[cols[c] for c in identify.LOG_COLUMNS], metadata=meta)
    m = identify.fit_motor(lg)
    assert m["tau"].contains(tau_true) and not m["tau"].contains(TAU)
    a = identify.fit_rolling_gain(lg, m)["rolling_gain"]
    assert a.contains(a_true) and not a.contains(A_PUB)


def test_confidence_level_widens_interval(log, motor_fit):
    m99 = identify.fit_motor(log, level=0.99)
    assert m99["tau"].half_width > motor_fit["tau"].half_width
    assert m99["tau"].value == pytest.approx(motor_fit["tau"].value, rel=1e-6)
    assert "95% CI" in str(motor_fit["tau"])


def test_bad_inputs(tmp_path, log):
    with pytest.raises(ValueError, match="does not exist"):
        identify.load_log(tmp_path / "nope.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,r_m,u_V,x_m\n0,0,0,0\n", encoding="utf-8")
    with pytest.raises(ValueError, match="theta_rad"):
        identify.load_log(bad)
    bad.write_text("t_s,r_m,u_V,x_m,theta_rad\n" + "0,0,0,0,0\n" * 3 + "0.03,0,x,0,0\n",
                   encoding="utf-8")
    with pytest.raises(ValueError, match="row 5, column 'u_V'"):
        identify.load_log(bad)
    t = np.arange(20) * 0.01
    with pytest.raises(ValueError, match="uniformly spaced"):
        identify.RunLog(t**2, t, t, t, t)
    with pytest.raises(ValueError, match="log.angle has 19 samples"):
        identify.RunLog(t, t, t, t, t[:-1])
    with pytest.raises(ValueError, match="tau = -1"):
        identify.motor_response(-1, 30.0, [0.0, 0.0], 0.01)
    with pytest.raises(ValueError, match="level = 1.5"):
        identify.fit_motor(log, level=1.5)
    with pytest.raises(ValueError, match="segment_s = 0.05"):
        identify.fit_rolling_gain(log, segment_s=0.05)
    with pytest.raises(TypeError, match="RunLog"):
        identify.fit_motor({"t": [0, 1]})
    assert math.isfinite(log.period)


# --- the closed loop of bblab.simulate and of the simulated rig -------------------------------

POLES = [-6 + 6j, -6 - 6j, -20, -60]   # the report's second design (§III)


def test_noise_free_simulation_gives_the_true_rolling_gain():
    """The spool equation must be the plant's: ẍ = a sin θ (no x·θ̇², as the sim rig)."""
    from bblab import design, simulate

    d = design.place(model.linear(), POLES)
    for pwm in (False, True):
        res = simulate.simulate(d, reference=0.02, duration_s=6.0, nonlinear=True,
                                centripetal=False, pwm=pwm)
        lg = identify.RunLog.from_result(res)
        assert lg.metadata["centripetal"] is False and lg.metadata["position_delay"] == 0
        m = identify.fit_motor(lg)
        assert m["tau"].value == pytest.approx(TAU, rel=1e-4)
        assert m["gain"].value == pytest.approx(KM, rel=1e-4)
        a = identify.fit_rolling_gain(lg, m)["rolling_gain"].value
        assert a == pytest.approx(A_PUB, rel=1e-3), pwm
        # the term the plant did not have biases a (the bug this test guards against)
        wrong = identify.fit_rolling_gain(lg, m, centripetal=True)["rolling_gain"].value
        assert abs(wrong / A_PUB - 1) > 0.01


@pytest.fixture(scope="module")
def rig_session():
    from bblab import design
    from bblab.rig import Rig

    d = design.place(model.linear(), POLES)
    with Rig.connect("sim", log_dir=False, seed=3) as rig:
        rig.set_design(d)
        rig.set_limits(angle_rad=1.5)
        return rig.step_experiment(0.02, duration_s=6.0)


def test_sim_rig_session_identifies_inside_the_intervals(rig_session):
    lg = identify.RunLog.from_result(rig_session)
    # a rig session: the commanded voltage goes through the PWM, the PING is one period late
    assert lg.metadata["pwm"] is True and lg.metadata["position_delay"] == 1
    assert lg.metadata["centripetal"] is False and lg.simulated
    assert len(lg) == rig_session.time.size - 1
    counts = lg.voltage * 255.0 / 12.0
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    m = identify.fit_motor(lg)
    assert m["tau"].contains(TAU) and m["gain"].contains(KM)
    assert m["tau"].half_width < 0.02 * TAU
    a = identify.fit_rolling_gain(lg, m)["rolling_gain"]
    assert a.contains(A_PUB) and not a.contains(A_COR)
    assert a.half_width < 0.02 * A_PUB
    # each correction matters: the logged command as the voltage, or x not shifted
    raw = identify.RunLog.from_result(rig_session, pwm=False)
    assert not identify.fit_motor(raw)["gain"].contains(KM)
    late = identify.RunLog.from_result(rig_session, position_delay=0)
    assert not identify.fit_rolling_gain(late, m)["rolling_gain"].contains(A_PUB)


def test_from_result_bad_inputs(rig_session):
    with pytest.raises(ValueError, match="position_delay = -1"):
        identify.RunLog.from_result(rig_session, position_delay=-1)
    with pytest.raises(ValueError, match="command_resolution_V = -0.001"):
        identify.RunLog.from_result(rig_session, command_resolution_V=-1e-3)
    with pytest.raises(TypeError, match="SimResult"):
        identify.RunLog.from_result({"time": [0.0]})
