"""bblab.model: Eq. 7 (published), the corrected variant, the nonlinear rhs."""
import numpy as np
import pytest

from bblab import model, params

REL = 1e-3   # docs/report-claims.md: 0.1 % on model entries


def test_published_reproduces_eq7():
    sys = model.linear()
    assert sys.A[1, 2] == pytest.approx(1.7758, rel=REL)      # printed
    assert sys.A[1, 2] == pytest.approx(1.7748, abs=1e-4)     # from the listed params
    assert sys.A[3, 3] == pytest.approx(-116.0426, rel=REL)
    assert sys.B[3, 0] == pytest.approx(3495.3, rel=REL)      # the printed 3.4953e-3 is a typo
    assert sys.A[2, 3] == 1.0                                  # Eq. 6 prints 1/(-Kt^2) here
    np.testing.assert_array_equal(sys.C, [[1, 0, 0, 0]])
    assert sys.state_labels == ["x", "x_dot", "theta", "theta_dot"]
    assert sys.input_labels == ["V"] and sys.output_labels == ["x"]


def test_published_transfer_function_matches_eq7():
    G = model.transfer_function()
    num, den = np.asarray(G.num[0][0], float), np.asarray(G.den[0][0], float)
    assert num[-1] == pytest.approx(6207.0014, rel=REL)
    np.testing.assert_allclose(den, [1, 116.0426, 0, 0, 0], rtol=REL, atol=1e-9)
    # same as the state space
    np.testing.assert_allclose(np.sort_complex(model.linear().poles()),
                               np.sort_complex(G.poles()), atol=1e-6)


def test_printed_b_typo_cannot_give_the_tf_gain():
    A, B = model.eq7_printed()
    assert A[1, 2] * B[3, 0] == pytest.approx(6.207e-3, rel=REL)   # 1e6 times too small
    assert A[1, 2] * 3495.3 == pytest.approx(6207.0, rel=REL)


def test_corrected_applies_both_errata():
    p = params.load()
    c = model.coefficients(variant="corrected")
    m, J, l, g = p.spool.mass, p.spool.inertia, p.spool.rolling_radius, p.gravity
    assert c.rolling_gain == pytest.approx(m * g * l**2 / J, rel=1e-12)
    assert c.rolling_gain == pytest.approx(2.167, abs=1e-3)
    assert c.input_gain == pytest.approx(3495.29 / 187.68, rel=REL)
    assert c.motor_pole == pytest.approx(116.04, rel=REL)


def test_each_correction_switches_on_its_own():
    gb = model.coefficients(variant="published", gearbox=True)
    pa = model.coefficients(variant="published", parallel_axis=True)
    assert gb.rolling_gain == pytest.approx(1.7748, abs=1e-4)
    assert gb.input_gain == pytest.approx(3495.29 / 187.68, rel=REL)
    assert pa.rolling_gain == pytest.approx(2.167, abs=1e-3)
    assert pa.input_gain == pytest.approx(3495.3, rel=REL)
    off = model.coefficients(variant="corrected", gearbox=False, parallel_axis=False)
    assert off.rolling_gain == pytest.approx(1.7748, abs=1e-4)


def test_corrected_refuses_contact_inertia_below_ml2():
    d = params.load().to_dict()
    d["spool"]["inertia"] = 1.5e-6
    with pytest.raises(ValueError, match=r"spool\.inertia = 1\.5e-06"):
        model.linear(d, "corrected")
    model.linear(d, "published")   # the published formula does not need it


def test_unknown_variant():
    with pytest.raises(ValueError, match=r"variant = 'fixed' is not allowed"):
        model.linear(variant="fixed")


def test_other_params_give_what_the_formulas_give():
    d = {"gravity": 9.81, "spool": {"mass": 0.05, "inertia": 2e-5, "rolling_radius": 0.01},
         "motor": {"torque_constant": 0.05, "resistance": 10.0, "system_inertia": 1e-6, "gear_ratio": 50}}
    sys = model.linear(d)
    assert sys.A[1, 2] == pytest.approx(0.05 * 9.81 / (0.05 + 2e-5 / 1e-4))
    assert sys.A[3, 3] == pytest.approx(-0.05**2 / (1e-6 * 10))
    assert sys.B[3, 0] == pytest.approx(0.05 / (1e-6 * 10))
    sysc = model.linear(d, "corrected")
    assert sysc.A[1, 2] == pytest.approx(0.05 * 9.81 * 1e-4 / 2e-5)
    assert sysc.B[3, 0] == pytest.approx(0.05 / (1e-6 * 10 * 50))


def test_nonlinear_rhs_linearizes_to_the_linear_model():
    f = model.nonlinear_rhs()
    sys = model.linear()
    eps = 1e-6
    J = np.zeros((4, 4))
    for i in range(4):
        dx = np.zeros(4)
        dx[i] = eps
        J[:, i] = (f(dx, 0.0) - f(-dx, 0.0)) / (2 * eps)
    np.testing.assert_allclose(J, sys.A, rtol=1e-6, atol=1e-6)
    Bn = (f(np.zeros(4), 1.0) - f(np.zeros(4), 0.0))
    np.testing.assert_allclose(Bn, sys.B[:, 0], rtol=1e-9)


def test_nonlinear_terms_sin_and_centripetal():
    c = model.coefficients()
    f = model.nonlinear_rhs()
    x = np.array([0.1, 0.0, 0.5, 2.0])
    d = f(x, 0.0)
    assert d[1] == pytest.approx(c.rolling_gain * np.sin(0.5) + c.centripetal * 0.1 * 4.0)
    assert c.centripetal == pytest.approx(0.0094 / (0.0094 + 9.06e-6 / 0.0146**2))
    # vectorized over scenarios
    X = np.stack([x, x * 0], axis=1)
    np.testing.assert_allclose(f(X, np.array([0.0, 0.0]))[:, 0], d)


def test_load_torque_through_gearbox():
    p = params.load()
    c = model.coefficients(load=True)
    assert c.load_gain == pytest.approx(p.spool.mass * p.gravity / (p.motor.gear_ratio * p.motor.system_inertia))
    cc = model.coefficients(variant="corrected", load=True)
    assert cc.load_gain == pytest.approx(c.load_gain / p.motor.gear_ratio)
    assert model.coefficients().load_gain == 0.0


def test_controllability_observability_full_rank():
    import control
    sys = model.linear()
    assert np.linalg.matrix_rank(control.ctrb(sys.A, sys.B)) == 4
    assert np.linalg.matrix_rank(control.obsv(sys.A, sys.C)) == 4


def test_matrices_are_the_state_space_of_linear():
    """model.matrices (numpy only, for `bblab model --json`) is linear()'s A, B, C, D."""
    for variant in model.VARIANTS:
        sys = model.linear(variant=variant)
        for got, want in zip(model.matrices(variant=variant), (sys.A, sys.B, sys.C, sys.D)):
            np.testing.assert_array_equal(got, want)
