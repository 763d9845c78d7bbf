"""Tests for bblab.check: the verdict machinery and the checks of notebooks 01-05.

References are pinned from the report (§II, §III, App. 4) and docs/report-claims.md, or written
out here by hand; each check is shown to pass the right answer, to fail a wrong one with a
specific hint, and to print one deterministic line.
"""

from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy import constants

from bblab import check
from bblab.teach.check import core, derivation, design, identification

m, J, Jc, l, g = sp.symbols("m_s J_s J_c l g")
Kt, R, Jsys, s = sp.symbols("K_t R J_sys s")
x, th, thd = sp.symbols("x theta theta_dot")

K1 = [9.6665, 2.5777, 0.5865, -0.0075]
K2 = [13.9198, 3.2479, 0.6386, -0.0069]


def line(capsys):
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1, out
    return out[0]


# --- core --------------------------------------------------------------------------------------

def test_topics_are_imported_automatically():
    folder = Path(check.__file__).parent
    files = {p.stem for p in folder.glob("*.py")} - {"__init__", "core"}
    assert set(check.TOPICS) == files
    for name in ("derivation", "identification", "design"):
        assert name in check.TOPICS
        assert getattr(check, name).__name__ == f"bblab.teach.check.{name}"


def test_topics_load_on_first_use():
    """Importing the checks imports no topic: sympy (check.derivation) only when used."""
    import subprocess
    import sys

    code = ("import sys; from bblab import check; "
            "print('sympy' in sys.modules, 'bblab.teach.check.derivation' in sys.modules); "
            "check.derivation; print('sympy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False", "True"]


def test_verdict_line_and_display(capsys):
    v = core.verdict(True, "the thing", "a hint")
    assert line(capsys) == "✓ the thing"
    assert v.ok and bool(v) and str(v) == "✓ the thing"
    assert v._ipython_display_() is None      # no second copy in Jupyter
    v = core.verdict(False, "the thing", "a hint")
    assert line(capsys) == "✗ a hint" and not v


def test_pass_line_does_not_depend_on_the_value(capsys):
    core.number(1.77480, 1.7748, "a")
    first = line(capsys)
    core.number(1.77495, 1.7748, "a")
    assert line(capsys) == first == "✓ a"


def test_close_tolerances():
    assert core.close(1.0009, 1.0, rtol=1e-3)
    assert not core.close(1.0011, 1.0, rtol=1e-3)
    assert core.close(0.0, 1e-7, atol=1e-6, rtol=0)
    assert not core.close(np.nan, 1.0)
    assert not core.close([1, 2], [1, 2, 3])
    assert core.close([1 + 1e-9j], [1.0])


@pytest.mark.parametrize("garbage", [None, "abc", [1, "x"], {"a": 1}, object(), [[1, 2], [3]]])
def test_checks_never_raise_on_garbage(garbage, capsys):
    for fn, args in [(core.number, (1.0, "q")), (core.numbers, ([1.0, 2.0], "q")),
                     (core.pole_set, ([0, -1], "p")), (core.integer, (4, "n"))]:
        v = fn(garbage, *args)
        assert not v.ok
        assert line(capsys).startswith("✗ ")
    v = core.expression(garbage, m, [m], "e")
    assert not v.ok and line(capsys).startswith("✗ e")


def test_numbers_hint_names_entries(capsys):
    core.numbers([1.0, 2.0, 3.5], [1.0, 2.0, 3.0], "K", unit="V/m")
    assert line(capsys) == "✗ K: entries [2] are not within 0.1% of the reference (yours: [3.5] V/m)"
    core.numbers([1.0, 2.0], [1.0, 2.0, 3.0], "K")
    assert "expected 3 numbers" in line(capsys)


def test_pole_set_any_order(capsys):
    assert core.pole_set([-5 - 5j, -60, -5 + 5j, -20], [-5 + 5j, -5 - 5j, -20, -60], "p").ok
    assert not core.pole_set([-5 - 5j, -60, -5 - 5j, -20], [-5 + 5j, -5 - 5j, -20, -60], "p").ok
    assert "near -5+5j" in capsys.readouterr().out


def test_expression_matches_by_name_and_form(capsys):
    a_real = sp.Symbol("m_s", real=True)     # different assumptions, same name
    assert core.expression(a_real * 2, 2 * m, ["m_s"], "e").ok
    assert core.expression(sp.expand((m + J) ** 2), (m + J) ** 2, ["m_s", "J_s"], "e").ok
    capsys.readouterr()
    assert not core.expression(m + x, m, ["m_s"], "e").ok
    assert "uses x" in line(capsys)
    assert not core.expression(sp.Eq(m, 1), m, ["m_s"], "e").ok


# --- derivation (notebooks 01, 02) ----------------------------------------------------------------

def test_newton_euler(capsys):
    assert derivation.newton_euler_acceleration(m * g * sp.sin(th) / (m + J / l**2)).ok
    assert derivation.newton_euler_acceleration(g * sp.sin(th) * m * l**2 / (m * l**2 + J)).ok
    capsys.readouterr()
    assert not derivation.newton_euler_acceleration(m * g * th / (m + J / l**2)).ok
    assert "linearized" in line(capsys)
    assert not derivation.newton_euler_acceleration(g * sp.sin(th)).ok
    assert "inertia is missing" in line(capsys)
    assert not derivation.newton_euler_acceleration(2 * m * g * sp.sin(th) / (m + J / l**2)).ok
    assert "constant factor of 2" in line(capsys)


def test_lagrange(capsys):
    ref = (m * g * sp.sin(th) + m * x * thd**2) / (m + Jc / l**2)
    assert derivation.lagrange_acceleration(ref).ok
    assert derivation.lagrange_acceleration(sp.apart(ref, x)).ok
    capsys.readouterr()
    assert not derivation.lagrange_acceleration(m * g * sp.sin(th) / (m + Jc / l**2)).ok
    assert "centripetal term" in line(capsys)
    assert not derivation.lagrange_acceleration(ref.subs(Jc, J)).ok
    assert "J_c" in line(capsys)


def test_rolling_gain(capsys):
    a_pub = 0.0094 * 9.8 / (0.0094 + 9.06e-6 / 0.0146**2)
    a_cor = 0.0094 * 9.8 * 0.0146**2 / 9.06e-6
    assert a_pub == pytest.approx(1.7748, abs=1e-4) and a_cor == pytest.approx(2.167, abs=1e-3)
    assert derivation.rolling_gain(a_pub).ok
    assert derivation.rolling_gain(1.7758).ok          # Eq. 7's print is within 0.1 %
    assert derivation.rolling_gain(a_cor, "corrected").ok
    capsys.readouterr()
    assert not derivation.rolling_gain(a_pub, "corrected").ok
    assert "parallel-axis" in line(capsys)
    assert not derivation.rolling_gain(a_cor, "published").ok
    assert "corrected value" in line(capsys)
    with pytest.raises(ValueError, match="variant"):
        derivation.rolling_gain(1.0, "other")


def test_motor(capsys):
    assert derivation.motor_tf(Kt / (s**2 * Jsys * R + s * Kt**2)).ok
    capsys.readouterr()
    assert not derivation.motor_tf(Kt / (s**2 * Jsys * R + Kt**2)).ok
    assert "App. 2" in line(capsys)
    assert not derivation.motor_tf(Kt / (s * Jsys * R + Kt**2)).ok
    assert "ω(s)/V(s)" in line(capsys)
    p = 0.0332**2 / (3.7994e-7 * 25)
    b = 0.0332 / (3.7994e-7 * 25)
    assert p == pytest.approx(116.0436, abs=1e-3) and b == pytest.approx(3495.29, abs=0.01)
    assert derivation.motor_entries(-p, b).ok
    assert derivation.motor_entries(-116.0426, 3495.3).ok    # as printed, typo fixed
    capsys.readouterr()
    assert not derivation.motor_entries(-116.0426, 3.4953e-3).ok
    assert "typo" in line(capsys)
    assert not derivation.motor_entries(p, b).ok
    assert "negative" in line(capsys)
    assert derivation.gearbox_input_gain(b / 187.68).ok
    capsys.readouterr()
    assert not derivation.gearbox_input_gain(b).ok
    assert "motor-shaft" in line(capsys)
    assert not derivation.gearbox_input_gain(b / 187.68**2).ok
    assert "once" in line(capsys)


# --- identification (notebook 03) -----------------------------------------------------------------

def test_identification(capsys):
    kt = 4.7 * 0.028349523125 * 9.80665 * 0.0254
    assert kt == pytest.approx(0.033189, abs=1e-6)
    assert identification.torque_constant(kt).ok
    capsys.readouterr()
    assert not identification.torque_constant(0.0332).ok
    assert "rounded" in line(capsys)
    assert not identification.torque_constant(4.7 * constants.ounce * constants.inch).ok
    assert "FORCE" in line(capsys)
    assert identification.system_inertia(3.7994e-7).ok        # §II's value
    capsys.readouterr()
    from bblab import params

    geo = params.load().extra["geometry"]
    load = params.beam_inertia(geo) + params.tilt_sensor_inertia(geo)   # output-shaft inertia
    assert load / 187.68**2 + 1.2e-7 == pytest.approx(3.7994e-7, rel=1e-3)
    assert not identification.system_inertia(load + 1.2e-7).ok
    assert "N²" in line(capsys)
    tau = 3.7994e-7 * 25 / 0.0332**2
    assert identification.motor_time_constant(tau, 1 / 0.0332).ok
    capsys.readouterr()
    assert not identification.motor_time_constant(1 / tau, 1 / 0.0332).ok
    assert "τ = 1/p" in line(capsys)
    assert not identification.motor_time_constant(tau, 0.0332).ok
    assert "1/K_t" in line(capsys)


def test_tau_interval(capsys):
    from bblab import identify

    fit = identify.fit_motor(identify.load_log(identification.EXAMPLE_LOG))
    e = fit["tau"]
    assert identification.tau_interval(e.ci_low, e.ci_high).ok
    assert identification.tau_interval(e.value - 1.96 * e.std_error,
                                       e.value + 1.96 * e.std_error).ok
    capsys.readouterr()
    assert not identification.tau_interval(e.value - e.std_error, e.value + e.std_error).ok
    assert "68%" in line(capsys)
    assert not identification.tau_interval(e.ci_high, e.ci_low).ok
    assert "lower bound" in line(capsys)


# --- design (notebooks 04, 05) --------------------------------------------------------------------

def test_open_loop_and_ranks(capsys):
    assert design.open_loop_poles([0, 0, 0, -116.0436]).ok
    assert design.open_loop_poles([-116.04, 1e-6, 0, -1e-6]).ok
    capsys.readouterr()
    assert not design.open_loop_poles([0, 0, 0, 116.0436]).ok
    assert "signs" in line(capsys)
    assert not design.open_loop_poles([0, 0, -116.0436]).ok
    assert design.ranks(4, 4).ok
    capsys.readouterr()
    assert not design.ranks(4, 3).ok
    assert "observability" in line(capsys)


def test_p_control(capsys):
    k = 0.5
    ab = 1.7748395 * 3495.2887
    roots = np.roots([1, 116.0436, 0, 0, k * ab])
    assert np.max(roots.real) > 0
    assert design.p_control_poles(roots, k).ok
    capsys.readouterr()
    assert not design.p_control_poles([0, 0, 0, -116.0436], k).ok
    assert "open-loop" in line(capsys)
    assert not design.p_control_poles(np.roots([1, 116.0436, 0, 0, 2 * k * ab]), k).ok


def test_pole_placement(capsys):
    assert design.dominant_poles([-5 + 5j, -5 - 5j]).ok
    assert design.dominant_poles([-5 - 5.0003j, -5 + 5.0003j]).ok
    capsys.readouterr()
    assert not design.dominant_poles([-5.75 + 5.75j, -5.75 - 5.75j]).ok
    assert "2% rule" in line(capsys)
    assert not design.dominant_poles([-6 + 6j, -6 - 6j]).ok
    for k, d in ((K1, 1), (K2, 2)):
        assert design.report_gain(k, d).ok
    assert design.report_gain([13.9274, 3.2497, 0.6386, -0.0069], 2).ok   # from listed params
    capsys.readouterr()
    assert not design.report_gain(K1, 2).ok
    assert "design 1" in line(capsys)
    assert not design.report_gain(np.array(K2) * 1e6, 2).ok
    assert "typo" in line(capsys)
    assert not design.report_gain(-np.array(K2), 2).ok
    assert "sign" in line(capsys)
    assert design.reference_gain(13.9198).ok
    capsys.readouterr()
    assert not design.reference_gain(1 / 13.9198).ok
    assert "inverse" in line(capsys)


def test_bryson_and_lqr(capsys):
    import control

    xm, um = [0.05, 0.5, 0.5, 10.0], 12.0
    Q = np.diag([400.0, 4.0, 4.0, 0.01])
    assert design.bryson_weights(Q, 1 / 144, xm, um).ok
    assert design.bryson_weights(Q, [[1 / 144]], xm, um).ok
    capsys.readouterr()
    assert not design.bryson_weights(np.diag(np.square(xm)), 1 / 144, xm, um).ok
    assert "INVERSE" in line(capsys)
    assert not design.bryson_weights(Q, 144, xm, um).ok
    assert "1/u_max²" in line(capsys)
    A = np.array([[0, 1, 0, 0], [0, 0, 1.7748395, 0], [0, 0, 0, 1], [0, 0, 0, -116.0436]])
    B = np.array([[0], [0], [0], [3495.2887]])
    K, _, _ = control.lqr(A, B, Q, [[1 / 144]])
    assert design.lqr_gain(K, xm, um).ok
    capsys.readouterr()
    assert not design.lqr_gain(-np.asarray(K), xm, um).ok
    assert "sign" in line(capsys)


# --- the report's figure numbers (data/figures/report_figures.json) ---------------------------------

def test_report_figures_json_agrees_with_the_report_and_an_independent_computation():
    import json

    import control

    path = Path(__file__).resolve().parent.parent / "bblab" / "data" / "figures" / "report_figures.json"
    rf = json.loads(path.read_text(encoding="utf-8"))
    assert rf["designs"]["1"]["K"] == K1 and rf["designs"]["2"]["K"] == K2
    assert tuple(rf["designs"]["2"]["K"]) == design.K_REPORT[2]
    f8 = rf["figures"]["8"]["published"]
    assert (f8["settling_time_s"], f8["overshoot_pct"], f8["steady_state_error_pct"]) == (2.9, 40.0, -16.0)
    # recompute Fig. 3/5/6 numbers on Eq. 7 (B typo fixed) with python-control directly
    A = np.array([[0, 1, 0, 0], [0, 0, 1.7758, 0], [0, 0, 0, 1], [0, 0, 0, -116.0426]])
    B = np.array([[0], [0], [0], [3495.3]])
    C = np.array([[1.0, 0, 0, 0]])
    t = np.linspace(0, 3, 30001)
    for n, poles in (("1", [-5 + 5j, -5 - 5j, -20, -60]), ("2", [-6 + 6j, -6 - 6j, -20, -60])):
        K = np.asarray(control.place(A, B, poles))
        nbar = -1.0 / (C @ np.linalg.solve(A - B @ K, B))[0, 0]
        cl = control.ss(A - B @ K, B * nbar, np.vstack([C, -K]), [[0], [nbar]])
        r = control.step_response(cl, t)
        x, u = 0.05 * r.outputs[0].reshape(-1), 0.05 * r.outputs[1].reshape(-1)
        info = control.step_info(x, t)
        peak_u = float(np.max(np.abs(u)))
        if n == "1":
            rep = rf["figures"]["3"]["reproduced"]
            assert info["SettlingTime"] == pytest.approx(rep["settling_time_s"], abs=5e-3)
            assert info["Overshoot"] == pytest.approx(rep["overshoot_pct"], abs=0.1)
            assert 1 / K[0, 0] == pytest.approx(rep["dc_gain"], rel=1e-3)
            assert peak_u == pytest.approx(rf["figures"]["6"]["reproduced"]["peak_voltage_V_design_1"], abs=0.01)
        else:
            rep = rf["figures"]["5"]["reproduced"]
            assert info["SettlingTime"] == pytest.approx(rep["design_2_settling_time_s"], abs=5e-3)
            assert info["Overshoot"] == pytest.approx(rep["design_2_overshoot_pct"], abs=0.1)
            assert nbar == pytest.approx(rep["nbar_V_per_m"], rel=1e-4)
            assert peak_u == pytest.approx(rf["figures"]["6"]["reproduced"]["peak_voltage_V_design_2"], abs=0.01)
