"""bblab.derive: the sympy derivation reproduces Eq. 7 and agrees with bblab.model."""
import numpy as np
import pytest
import sympy as sp

from bblab import derive, model


def test_newton_euler_matches_app1():
    d = derive.spool_newton_euler()
    m, J, l, g = (derive.SYMBOLS[k] for k in ("m_s", "J_s", "l", "g"))
    assert sp.simplify(d.B[1, 0] - m * g / (m + J / l**2)) == 0


def test_lagrange_has_sin_and_centripetal_terms():
    d = derive.spool_lagrange()
    x, xd, th, thd = sp.symbols("x x_dot theta theta_dot", real=True)
    m, Jc, l, g = (derive.SYMBOLS[k] for k in ("m_s", "J_c", "l", "g"))
    acc = d.rhs[1]
    expected = (m * g * sp.sin(th) + m * x * thd**2) / (m + Jc / l**2)
    assert sp.simplify(acc - expected) == 0


def test_newton_and_lagrange_agree_at_small_angles():
    """Lagrange (centre inertia) and App. 1 with the centre inertia give the same linear gain."""
    lag = derive.spool_lagrange()
    ne = derive.spool_newton_euler(derive.SYMBOLS["J_c"])
    assert sp.simplify(lag.B[1, 0] - ne.B[1, 0]) == 0
    # numerically, with the rotating-beam term negligible at small angle and rate
    v = derive.symbol_values()
    f_lag = lag.lambdified()["rhs"]
    args = [v[p.name] for p in lag.parameters]
    a_lin = float(ne.numeric(v)["B"][1, 0])
    acc = np.array(f_lag([0.01, 0.0], [1e-3, 1e-3], *args), dtype=float).ravel()[1]
    assert acc == pytest.approx(a_lin * 1e-3, rel=1e-3)


def test_parallel_axis_double_count_is_visible():
    v = derive.symbol_values()
    pub = derive.combined("published").numeric(v)
    cor = derive.combined("published", parallel_axis=True).numeric(v)
    assert pub["A"][1, 2] == pytest.approx(1.7748, abs=1e-4)
    assert cor["A"][1, 2] == pytest.approx(v["m_s"] * v["g"] * v["l"]**2 / v["J_s"], rel=1e-12)


def test_motor_matches_app2_and_eq4():
    d = derive.motor()
    Kt, R, Js = (derive.SYMBOLS[k] for k in ("K_t", "R", "J_sys"))
    assert sp.simplify(d.A[1, 1] + Kt**2 / (Js * R)) == 0
    assert sp.simplify(d.B[1, 0] - Kt / (Js * R)) == 0
    dg = derive.motor(gearbox=True)
    assert sp.simplify(dg.B[1, 0] - Kt / (Js * R * derive.SYMBOLS["N"])) == 0


@pytest.mark.parametrize("variant", ["published", "corrected"])
def test_symbolic_and_numeric_models_agree(variant):
    e = derive.combined(variant).numeric(derive.symbol_values())
    sys = model.linear(variant=variant)
    np.testing.assert_allclose(e["A"], sys.A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(e["B"], sys.B, rtol=1e-12)
    G = model.transfer_function(variant=variant)
    np.testing.assert_allclose(e["num"], np.asarray(G.num[0][0], float), rtol=1e-12)
    np.testing.assert_allclose(e["den"], np.asarray(G.den[0][0], float), rtol=1e-12, atol=1e-12)


def test_eq7_from_symbols():
    e = derive.combined().numeric(derive.symbol_values())
    assert e["A"][1, 2] == pytest.approx(1.7758, rel=1e-3)
    assert e["A"][3, 3] == pytest.approx(-116.0426, rel=1e-3)
    assert e["B"][3, 0] == pytest.approx(3495.3, rel=1e-3)
    assert e["num"][-1] == pytest.approx(6207.0014, rel=1e-3)
