"""Tests for bblab.design, bblab.estimators and bblab.sampled.

Numbers are pinned from docs/report-claims.md ("Design" and
"Implementation" tables) or from independent computations written out here (scipy's
Riccati solvers, matrix exponentials, hand-built loop matrices).
"""

import control
import numpy as np
import pytest
import scipy.linalg

from bblab import design, estimators, model, sampled

# Eq. 7 as printed, with the B typo fixed (3.4953e-3 -> 3495.3, docs/report-claims.md)
A7 = np.array([[0, 1, 0, 0], [0, 0, 1.7758, 0], [0, 0, 0, 1], [0, 0, 0, -116.0426]], dtype=float)
B7 = np.array([[0.0], [0.0], [0.0], [3495.3]])
C7 = np.array([[1.0, 0, 0, 0]])
EQ7 = control.ss(A7, B7, C7, 0)

P1 = [-5 + 5j, -5 - 5j, -20, -60]
P2 = [-6 + 6j, -6 - 6j, -20, -60]
K1_REPORT = [9.6665, 2.5777, 0.5865, -0.0075]
K2_REPORT = [13.9198, 3.2479, 0.6386, -0.0069]


def close_to_printed(K, printed, rel=1e-3):
    """0.1 % (docs/report-claims.md tolerance), or half a unit of the last printed decimal."""
    K, printed = np.asarray(K), np.asarray(printed)
    return np.all(np.abs(K - printed) <= np.maximum(rel * np.abs(printed), 5e-5))


@pytest.fixture(scope="module")
def plant():
    return model.linear()


def test_ranks(plant):
    for s in (EQ7, plant):
        assert design.controllability(s).rank == 4
        assert design.observability(s).rank == 4
        assert design.controllability(s).full
    # a plant with an uncontrollable mode
    bad = control.ss(np.diag([-1.0, -2.0]), [[1.0], [0.0]], [[1.0, 1.0]], 0)
    assert design.controllability(bad).rank == 1
    with pytest.raises(ValueError, match="not controllable"):
        design.place(bad, [-1, -3])


def test_specs_to_poles_report_story():
    d = design.specs_to_poles(4.33, 0.8)
    # independent: ζ = 1/√2 gives 4.32 % overshoot; Ts = 4/σ
    assert d.zeta == pytest.approx(1 / np.sqrt(2), abs=5e-4)
    assert d.sigma == pytest.approx(5.0)
    assert d.wd == pytest.approx(5.0, abs=0.01)
    assert d.poles[0].imag > 0 and d.poles[0].conjugate() == pytest.approx(d.poles[1])
    env = design.specs_to_poles(4.33, 0.8, rule="envelope")
    assert env.sigma == pytest.approx(-np.log(0.02 * np.sqrt(1 - env.zeta**2)) / 0.8)
    with pytest.raises(ValueError, match="overshoot_pct"):
        design.specs_to_poles(0, 0.8)
    with pytest.raises(ValueError, match="settling_time_s"):
        design.specs_to_poles(4.33, -1)


@pytest.mark.parametrize("sysname", ["eq7", "model"])
def test_report_gains(plant, sysname):
    s = EQ7 if sysname == "eq7" else plant
    k1 = design.place(s, P1)
    k2 = design.place(s, P2)
    assert close_to_printed(k1.K, K1_REPORT)
    assert close_to_printed(k2.K, K2_REPORT)
    np.testing.assert_allclose(
        np.sort_complex(k2.poles), np.sort_complex(np.array(P2, complex)), rtol=1e-8
    )
    assert k1.method == "place"


def test_report_step_metrics(plant):
    """−6±6j: OS 3.73 % (3.74 reproduced), Ts 0.769 s; −5±5j: 3.93 %, 0.911 s; peak |u| 0.75/0.53 V."""
    t = np.linspace(0, 3, 30001)
    s1 = design.place(plant, P1).step(0.05, t)
    s2 = design.place(plant, P2).step(0.05, t)
    assert s2.metrics.overshoot_pct == pytest.approx(3.73, abs=0.1)
    assert s2.metrics.settling_time_s == pytest.approx(0.769, abs=0.005)
    assert s1.metrics.overshoot_pct == pytest.approx(3.93, abs=0.1)
    assert s1.metrics.settling_time_s == pytest.approx(0.911, abs=0.005)
    assert s1.metrics.overshoot_pct < 4.33 and s1.metrics.settling_time_s > 0.8  # "0.1 s too slow"
    assert s2.metrics.peak_control_V == pytest.approx(0.75, abs=0.01)
    assert s1.metrics.peak_control_V == pytest.approx(0.53, abs=0.01)
    assert s2.metrics.peak_control_V < 1.0
    assert s2.metrics.steady_state_error == pytest.approx(0.0, abs=1e-6)
    # agrees with control.step_info on the closed loop itself
    cl = design.place(plant, P2).closed_loop()
    info = control.step_info(cl[0, 0], t)
    assert s2.metrics.settling_time_s == pytest.approx(info["SettlingTime"], abs=1e-3)
    assert s2.metrics.overshoot_pct == pytest.approx(info["Overshoot"], abs=1e-3)


def test_spec_check_story(plant):
    r1 = design.spec_check(plant, P1, 4.33, 0.8)
    r2 = design.spec_check(plant, P2, 4.33, 0.8)
    assert r1["meets_overshoot"] and not r1["meets_settling"]
    assert r2["meets_overshoot"] and r2["meets_settling"]


def test_nbar_equals_k0_and_no_nbar_error(plant):
    for P in (P1, P2, [-3, -4, -5, -7]):
        d = design.place(plant, P)
        # general formula, computed independently
        Acl = plant.A - plant.B @ d.K[None]
        nbar = -1.0 / (plant.C @ np.linalg.solve(Acl, plant.B))[0, 0]
        assert d.Nbar == pytest.approx(nbar, rel=1e-10)
        assert d.Nbar == pytest.approx(d.K[0], rel=1e-8)
    d2 = design.place(plant, P2)
    no = d2.step(0.05, np.linspace(0, 3, 30001), nbar=False)
    assert no.metrics.final_value / 0.05 == pytest.approx(1 / d2.K[0], rel=1e-4)
    assert 1 / d2.K[0] == pytest.approx(0.0718, abs=1e-4)
    assert no.metrics.steady_state_error == pytest.approx(1 / d2.K[0] - 1, rel=1e-4)


def test_repeated_poles_use_acker(plant):
    poles = [-6, -6, -20, -20]
    with pytest.raises(ValueError):
        control.place(plant.A, plant.B, poles)  # why the fallback exists
    d = design.place(plant, poles)
    assert d.method == "acker"
    # independent: characteristic polynomial of A − BK
    np.testing.assert_allclose(np.poly(plant.A - plant.B @ d.K[None]), np.poly(poles), rtol=1e-6)


@pytest.mark.parametrize(
    "poles, match",
    [
        ([-6 + 6j, -6 - 5j, -20, -60], "not a conjugate set"),
        ([-6 + 6j, -20, -60, -70], "no conjugate partner"),
        ([-6 + 6j, -6 - 6j, -20], "has 3 values; allowed: exactly 4"),
        ([-1, -2, -3, -4, -5], "has 5 values"),
        ([-1, -2, np.nan, -4], "non-finite"),
    ],
)
def test_bad_poles(plant, poles, match):
    with pytest.raises(ValueError, match=match):
        design.place(plant, poles)


def test_lqr_bryson_riccati(plant):
    d = design.lqr_bryson(plant, (0.05, 0.5, 0.5, 10.0), 12.0)
    Q = np.diag(1 / np.array([0.05, 0.5, 0.5, 10.0]) ** 2)
    R = np.array([[1 / 144.0]])
    P = scipy.linalg.solve_continuous_are(plant.A, plant.B, Q, R)
    np.testing.assert_allclose(d.K, (np.linalg.solve(R, plant.B.T @ P)).ravel(), rtol=1e-6)
    # for this integrator chain, K[0] = sqrt(q11/r) = u_max/x_max exactly
    assert d.K[0] == pytest.approx(12.0 / 0.05, rel=1e-6)
    assert np.all(d.poles.real < 0)
    assert d.Nbar == pytest.approx(d.K[0], rel=1e-8)
    with pytest.raises(ValueError, match="x_max"):
        design.lqr_bryson(plant, (0.05, -1, 0.5, 10.0), 12.0)


def test_report_gains_are_not_lqr_optimal(plant):
    """The report's "very close" LQR claim can only be approximate: |1+L(jω)| dips below 1."""
    w = np.logspace(-2, 4, 4000)
    for P in (P1, P2):
        K = design.place(plant, P).K
        L = np.array(
            [K @ np.linalg.solve(1j * wi * np.eye(4) - plant.A, plant.B)[:, 0] for wi in w]
        )
        independent = np.min(np.abs(1 + L))
        m, _ = design.return_difference(plant, K)
        assert independent < 1 and m < 1
        assert m == pytest.approx(independent, abs=5e-3)
    lq, err = design.closest_lqr(plant, design.place(plant, P2).K)
    assert lq.K[3] > 0  # LQR gives a positive θ̇ gain where place gave a negative one
    assert np.max(np.abs(err)) > 0.1


def test_return_difference_is_python_controls_frequency_response(plant):
    """The batched solve gives what evaluating control.ss(A, B, K, 0) at jω gives."""
    import control

    K = design.place(plant, P2).K
    w = np.logspace(-2, 4, 500)
    ref = np.abs(1 + np.asarray(control.ss(plant.A, plant.B, K.reshape(1, -1), [[0.0]])(1j * w))
                 .reshape(-1))
    m, wm = design.return_difference(plant, K, omega=w)
    assert m == pytest.approx(ref.min(), rel=1e-12) and wm == w[np.argmin(ref)]


def test_integral_action(plant):
    d = design.place_integral(plant, P2 + [-4])
    cl = d.closed_loop()
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(cl.A)),
        np.sort_complex(np.array(P2 + [-4], complex)),
        rtol=1e-6,
    )
    assert control.dcgain(cl[0, 0]) == pytest.approx(1.0, rel=1e-9)
    # an input disturbance (friction-like offset voltage) leaves no steady-state error
    Bd = np.vstack([plant.B, [[0.0]]])
    dist = control.ss(cl.A, Bd, cl.C[:1], 0)
    assert abs(control.dcgain(dist)) < 1e-9
    # without integral action the same disturbance does leave an error
    d0 = design.place(plant, P2)
    assert (
        abs(control.dcgain(control.ss(plant.A - plant.B @ d0.K[None], plant.B, plant.C, 0))) > 0.01
    )
    with pytest.raises(ValueError, match="exactly 5"):
        design.place_integral(plant, P2)


def test_luenberger_and_kalman(plant):
    C = design.MEASURED_OUTPUTS
    o = design.luenberger(plant, [-30, -31, -32, -33])
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(plant.A - o.L @ C).real), [-33, -32, -31, -30], rtol=1e-6
    )
    assert design.Observer is estimators.Observer
    k = design.kalman(plant, 0.1, [1e-6, 1e-5])
    # independent: the filter Riccati equation is the dual of the control one
    Rn = np.diag([1e-6, 1e-5])
    P = scipy.linalg.solve_continuous_are(plant.A.T, C.T, plant.B @ plant.B.T * 0.1, Rn)
    np.testing.assert_allclose(k.L, P @ C.T @ np.linalg.inv(Rn), rtol=1e-5)
    assert np.all(np.linalg.eigvals(plant.A - k.L @ C).real < 0)
    with pytest.raises(ValueError, match="process_noise"):
        design.kalman(plant, -1, [1e-6, 1e-5])


def test_discrete_kalman_is_the_current_form_of_the_steady_state_filter(plant):
    # independent: the prior covariance from scipy's discrete Riccati equation (filter form:
    # the dual of control), M = P C^T (C P C^T + R)^-1 the current-estimator gain
    sd = design.discretize(plant, 100)
    C = design.MEASURED_OUTPUTS
    q, r = 0.01, [(0.2e-3) ** 2, (0.5e-3) ** 2]
    o = design.discrete_kalman(plant, 100, q, r)
    R = np.diag(r)
    P = scipy.linalg.solve_discrete_are(sd.A.T, C.T, sd.B @ sd.B.T * q, R)
    np.testing.assert_allclose(o.L, P @ C.T @ np.linalg.inv(C @ P @ C.T + R), rtol=1e-6)
    assert o.kind == "discrete" and o.sys.dt == pytest.approx(0.01)
    assert np.all(np.abs(o.poles) < 1)
    np.testing.assert_allclose(np.sort(np.abs(o.poles)),
                               np.sort(np.abs(np.linalg.eigvals(sd.A - o.L @ C @ sd.A))))
    with pytest.raises(ValueError, match="measurement_noise"):
        design.discrete_kalman(plant, 100, q, [1e-6])
    with pytest.raises(ValueError, match="process_noise"):
        design.discrete_kalman(plant, 100, 0.0, r)


def test_discrete_design(plant):
    sd = design.discretize(plant, 100)
    np.testing.assert_allclose(sd.A, scipy.linalg.expm(plant.A * 0.01), rtol=1e-10, atol=1e-14)
    d = design.dlqr_bryson(plant, 100)
    Q, R = design.bryson_weights(*design.BRYSON_DEFAULT)
    P = scipy.linalg.solve_discrete_are(sd.A, sd.B, Q, R)
    Kd = np.linalg.solve(R + sd.B.T @ P @ sd.B, sd.B.T @ P @ sd.A).ravel()
    np.testing.assert_allclose(d.K, Kd, rtol=1e-6)
    assert np.all(np.abs(d.poles) < 1)
    # discrete Nbar makes the DC gain 1
    Acl = sd.A - sd.B @ d.K[None]
    dc = (sd.C @ np.linalg.solve(np.eye(4) - Acl, sd.B))[0, 0] * d.Nbar
    assert dc == pytest.approx(1.0, rel=1e-9)
    ob = design.discrete_observer(plant, 100, np.exp(np.array([-30, -31, -32, -33]) / 100))
    np.testing.assert_allclose(
        np.sort(np.abs(ob.poles)), np.sort(np.exp(np.array([-30, -31, -32, -33]) / 100)), rtol=1e-6
    )
    with pytest.raises(ValueError, match="rate_hz"):
        design.discretize(plant, 0)


def _backward_difference_loop(sysc, K, fs):
    """Independent construction: z = [x(4), x[k-1], θ[k-1]], v = (p[k] − p[k−1])/T."""
    T = 1 / fs
    sd = control.c2d(sysc, T)
    Ku = np.array([-(K[0] + K[1] / T), 0, -(K[2] + K[3] / T), 0, K[1] / T, K[3] / T])
    M = np.zeros((6, 6))
    M[:4, :4] = sd.A
    M[:4, :] += sd.B @ Ku[None, :]
    M[4, 0] = 1
    M[5, 2] = 1
    return max(abs(np.linalg.eigvals(M)))


def test_sampled_loop_10hz_vs_100hz(plant):
    """docs/report-claims.md: 1.056 (1.156 backward differences) at 10 Hz, 0.941 (0.933) at 100 Hz."""
    K = design.place(plant, P2).K
    expected = {
        (10, "true"): 1.056,
        (10, "difference"): 1.156,
        (100, "true"): 0.941,
        (100, "difference"): 0.933,
    }
    for (fs, vel), rho in expected.items():
        loop = design.sampled_loop(plant, K, fs, velocity=vel)
        assert loop.spectral_radius == pytest.approx(rho, abs=6e-4), (fs, vel)
        assert loop.stable == (rho < 1)
    for fs in (10, 100):
        assert design.sampled_loop(
            plant, K, fs, velocity="difference"
        ).spectral_radius == pytest.approx(_backward_difference_loop(plant, K, fs), rel=1e-9)
    # independent: true-state loop is eig(Φ − ΓK)
    sd = control.c2d(plant, 0.1)
    assert design.sampled_loop(plant, K, 10).spectral_radius == pytest.approx(
        max(abs(np.linalg.eigvals(sd.A - sd.B @ K[None]))), rel=1e-12
    )
    assert sampled.sampled_loop is design.sampled_loop


def test_sampled_loop_options(plant):
    K = design.place(plant, P2).K
    base = design.sampled_loop(plant, K, 100)
    delayed = design.sampled_loop(plant, K, 100, delay=True)
    assert delayed.A.shape == (5, 5)
    ob = design.discrete_observer(plant, 100, np.exp(np.array([-40, -41, -42, -43]) / 100))
    withobs = design.sampled_loop(plant, K, 100, velocity="observer", observer=ob)
    # separation principle: controller poles ∪ estimator poles
    ev = np.linalg.eigvals(withobs.A)
    for z in np.concatenate([np.linalg.eigvals(base.A), ob.poles]):
        assert np.min(np.abs(ev - z)) < 1e-6
    filt = design.sampled_loop(plant, K, 100, velocity="difference", alpha=0.5)
    assert filt.stable
    with pytest.raises(ValueError, match="alpha"):
        design.sampled_loop(plant, K, 100, velocity="difference", alpha=1.0)
    with pytest.raises(ValueError, match="observer"):
        design.sampled_loop(plant, K, 100, velocity="observer")
    with pytest.raises(ValueError, match="velocity"):
        design.sampled_loop(plant, K, 100, velocity="guess")
