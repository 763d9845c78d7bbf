"""Tests for bblab.tuning.

Numbers are pinned from docs/report-claims.md ("Design" table) or computed
independently here (control.step_response on a dense grid, control.place on Eq. 7 as
printed).
"""

import control
import numpy as np
import pytest

from bblab import tuning

# Eq. 7 as printed, B typo fixed (docs/report-claims.md), to compare with the report's printed K
A7 = np.array([[0, 1, 0, 0], [0, 0, 1.7758, 0], [0, 0, 0, 1], [0, 0, 0, -116.0426]], dtype=float)
B7 = np.array([[0.0], [0.0], [0.0], [3495.3]])
EQ7 = control.ss(A7, B7, [[1.0, 0, 0, 0]], 0)
K1_REPORT = [9.6665, 2.5777, 0.5865, -0.0075]
K2_REPORT = [13.9198, 3.2479, 0.6386, -0.0069]


def test_dominant_poles_and_errors():
    assert tuning.dominant_poles(5, 5) == (-5 + 5j, -5 - 5j, -20, -60)
    assert tuning.dominant_poles(3, 0, fast=(-10, -30)) == (-3, -3, -10, -30)
    with pytest.raises(ValueError, match=r"sigma = -1\.0 is out of range"):
        tuning.dominant_poles(-1, 5)
    with pytest.raises(ValueError, match="omega"):
        tuning.dominant_poles(5, -1)
    with pytest.raises(ValueError, match="fast"):
        tuning.dominant_poles(5, 5, fast=(-20, 3))


def test_report_designs_on_eq7():
    """The report's K, OS and Ts (docs/report-claims.md 'Design' table), within its tolerances."""
    s2 = tuning.step_for_poles(6, 6, sys=EQ7)
    assert np.allclose(s2.K, K2_REPORT, rtol=1e-3, atol=5e-5)
    assert s2.metrics.overshoot_pct == pytest.approx(3.74, abs=0.1)
    assert s2.metrics.settling_time_s == pytest.approx(0.769, abs=0.005)
    assert s2.metrics.peak_control_V == pytest.approx(0.75, abs=0.005)
    assert s2.Nbar == pytest.approx(s2.K[0], rel=1e-9)
    s1 = tuning.step_for_poles(5, 5, sys=EQ7)
    assert np.allclose(s1.K, K1_REPORT, rtol=1e-3, atol=5e-5)
    assert s1.metrics.overshoot_pct == pytest.approx(3.93, abs=0.1)
    assert s1.metrics.settling_time_s == pytest.approx(0.911, abs=0.005)
    assert s1.metrics.peak_control_V == pytest.approx(0.53, abs=0.005)


def test_without_nbar_dc_gain_is_one_over_k0():
    s = tuning.step_for_gains(K2_REPORT, Nbar=1.0, sys=EQ7, horizon_s=6.0, samples=6001)
    assert s.position[-1] / 0.05 == pytest.approx(1 / K2_REPORT[0], rel=1e-3)
    assert s.position[-1] / 0.05 == pytest.approx(0.0718, abs=1e-4)


@pytest.mark.parametrize(
    "poles",
    [(-6 + 6j, -6 - 6j, -20, -60), (-2 + 9j, -2 - 9j, -20, -60), (-6, -6, -20, -60),
     (-1 + 0.5j, -1 - 0.5j, -20, -20)],
)
def test_fast_step_matches_control_step_response(poles):
    """The lfilter path equals python-control's own step response on the same grid."""
    sys = control.ss(A7, B7, [[1.0, 0, 0, 0]], 0)
    K = np.asarray(control.acker(A7, B7, poles)).ravel()
    t = np.linspace(0, 4, 801)
    s = tuning.step_for_gains(K, sys=sys, horizon_s=4, samples=801)
    cl = control.ss(A7 - B7 @ K[None], B7 * K[0], np.vstack([[1.0, 0, 0, 0], -K]), [[0], [K[0]]])
    ref = control.step_response(cl, t)
    assert np.max(np.abs(s.position - 0.05 * ref.outputs[0])) < 1e-9
    assert np.max(np.abs(s.control - 0.05 * ref.outputs[1])) < 1e-7


def test_evaluate_specs_report_story():
    v1 = tuning.evaluate_specs(tuning.step_for_poles(5, 5))
    assert v1.meets_overshoot and not v1.meets_settling and not v1.passed
    v2 = tuning.evaluate_specs(tuning.step_for_poles(6, 6))
    assert v2.passed
    text = v2.summary()
    assert "PASS" in text and "3.74 %" in text and "0.770 s" in text
    assert "-0.00" not in tuning.evaluate_specs(tuning.step_for_poles(5, 5)).summary()
    # overshoot spec: ζ = 0.5 overshoots about 16 % (second-order formula)
    v = tuning.evaluate_specs(tuning.step_for_poles(8, 8 * np.sqrt(3), fast=(-80, -90)))
    assert v.overshoot_pct == pytest.approx(16.3, abs=1.5) and not v.meets_overshoot
    with pytest.raises(TypeError, match="StepMetrics"):
        tuning.evaluate_specs(3.0)


def test_unstable_gains_fail_cleanly():
    # the report's final rig K, read in the published model's units, is unstable there
    s = tuning.step_for_gains([10.7, 3.5, 5, -0.1])
    assert not s.stable
    v = tuning.evaluate_specs(s)
    assert not v.passed and not v.stable
    assert "unstable" in v.summary()


def test_bad_inputs():
    with pytest.raises(ValueError, match="K = .* allowed: 4 finite gains"):
        tuning.step_for_gains([1, 2, 3])
    with pytest.raises(ValueError, match="amplitude"):
        tuning.step_for_gains(K2_REPORT, amplitude=0.0)
    with pytest.raises(ValueError, match="horizon_s"):
        tuning.step_for_gains(K2_REPORT, horizon_s=-1)
    with pytest.raises(ValueError, match="specs.band"):
        tuning.Specs(band=2.0)


def test_plot_draws_bands():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = tuning.step_for_poles(6, 6).plot()
    assert axes[0].get_ylabel() == "spool position x (cm)"
    assert axes[1].get_ylabel() == "x − r (% of step)"
    assert axes[2].get_ylabel() == "motor voltage u (V)"
    # the ±2 % band is visible: it spans at least a quarter of the zoomed panel (issue 10)
    lo, hi = axes[1].get_ylim()
    assert 4.0 / (hi - lo) >= 0.25
    two = tuning.step_for_poles(6, 6).plot(plt.subplots(2, 1)[1])
    assert two[1].get_ylabel() == "motor voltage u (V)"
    plt.close("all")


def _spectral_radius_100hz(K):
    """Independent: ZOH plant at 100 Hz (scipy expm) with true-state feedback."""
    import scipy.linalg

    A = np.array([[0, 1, 0, 0], [0, 0, 1.7748, 0], [0, 0, 0, 1], [0, 0, 0, -116.0436]])
    B = np.array([0, 0, 0, 3495.29])
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A * 0.01, B * 0.01
    E = scipy.linalg.expm(M)
    return max(abs(np.linalg.eigvals(E[:4, :4] - np.outer(E[:4, 4], K))))


def test_robustness_map_agrees_with_spectral_radius(capsys):
    base = tuning.step_for_poles(6, 6).K
    kx, ka = np.array([4.0, 14.0, 60.0]), np.array([-0.2, 0.64])
    m = tuning.robustness_map(kx, ka, runs=3, spread=0.0, duration_s=4.0, progress="text")
    assert capsys.readouterr().out.endswith("robustness map: 2/2\n")
    assert m.stable_fraction.shape == (2, 3) and m.runs == 3
    for iy, k2 in enumerate(ka):
        for ix, k0 in enumerate(kx):
            K = base.copy()
            K[0], K[2] = k0, k2
            rho = _spectral_radius_100hz(K)
            assert m.stable_fraction[iy, ix] == (1.0 if rho < 0.999 else 0.0), (k0, k2, rho)
    # the design itself meets the specs at 100 Hz with no spread (OS < 4.33 %, Ts < 0.8 s)
    assert m.pass_fraction[1, 1] == 1.0
    assert m.best()["k_position"] == 14.0 and m.best()["k_angle"] == 0.64
    with pytest.raises(ValueError, match="k_position"):
        tuning.robustness_map([-1.0], [0.5], runs=1, progress=None)
    with pytest.raises(ValueError, match="runs"):
        tuning.robustness_map([1.0], [0.5], runs=0, progress=None)
    with pytest.raises(ValueError, match="progress"):
        tuning.robustness_map([1.0], [0.5], runs=1, progress="bar")


def test_robustness_map_plot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = tuning.robustness_map([10.0, 14.0], [0.5, 0.64], runs=2, duration_s=2.0, progress=None)
    ax = m.plot(mark={"design": (14.0, 0.64)})
    assert ax.get_xlabel() == "position gain K[0] (V/m)"
    with pytest.raises(ValueError, match="what"):
        m.plot(what="nope")
    plt.close("all")


def test_tuner_wires_sliders_to_the_pure_functions():
    w = tuning.tuner("poles")
    assert w.verdict.passed  # starts at −6 ± 6j
    w.sliders["sigma"].value = 5.0
    w.sliders["omega"].value = 5.0
    ref = tuning.evaluate_specs(tuning.step_for_poles(5, 5))
    assert w.verdict.settling_time_s == pytest.approx(ref.settling_time_s)
    assert not w.verdict.passed
    g = tuning.tuner("gains")
    g.sliders["K3"].value = 0.05
    assert "K = [" in g.children[0].children[1].value
    with pytest.raises(ValueError, match="mode"):
        tuning.tuner("knobs")


def test_tuner_updates_one_figure_in_place():
    """A slider move puts the new step into the same figure's lines (no new figure) and sends
    the picture to the Image widget; the axes are redrawn only when a limit changes."""
    w = tuning.tuner("poles")
    fig, lines = w.figure.figure, list(w.figure.lines)
    png0 = w.image.value
    assert png0[:8] == b"\x89PNG\r\n\x1a\n"
    for sigma in (6.1, 6.2, 6.3):
        w.sliders["sigma"].value = sigma
        ref = tuning.step_for_poles(sigma, 6.0)
        assert w.figure.figure is fig and w.figure.lines == lines
        np.testing.assert_array_equal(lines[0].get_xdata(), ref.time)
        np.testing.assert_allclose(lines[0].get_ydata(), 100 * ref.position, rtol=1e-12)
        np.testing.assert_allclose(lines[2].get_ydata(), ref.control, rtol=1e-12)
    assert w.image.value != png0
    assert w.figure.full_draws + w.figure.blits == 4
    assert w.figure.blits >= 2          # the voltage axis keeps its limits for small moves
    # a slow design: a longer record, so the time axis (and the whole figure) is redrawn
    full = w.figure.full_draws
    w.sliders["sigma"].value = 1.0
    assert w.figure.full_draws == full + 1
    assert w.figure.axes[0].get_xlim()[1] == pytest.approx(w.result.time[-1])


def test_tuner_figure_shows_an_unstable_loop():
    w = tuning.tuner("gains")
    w.sliders["K2"].value = -1.0         # unstable: the traces run away; the plot still draws
    assert not w.verdict.stable
    assert w.image.value[:4] == b"\x89PNG"
    lo, hi = w.figure.axes[-1].get_ylim()
    assert np.isfinite(lo) and np.isfinite(hi)


def test_step_functions_run_single_threaded(monkeypatch):
    """The slider's linear algebra runs with BLAS on one thread (issue 12: with the default
    threads a 5x5 expm waited milliseconds for threads on a busy machine)."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    seen = []
    real = tuning._linear_step

    def spy(*args):
        seen.append({i["num_threads"] for i in threadpoolctl.threadpool_info()
                     if i["user_api"] == "blas"})
        return real(*args)

    monkeypatch.setattr(tuning, "_linear_step", spy)
    tuning.step_for_poles(6, 6)
    tuning.step_for_gains(K2_REPORT)
    assert seen and all(s == {1} for s in seen)


def test_assess_matches_an_independent_sampled_step():
    """Ideal 100 Hz loop: the nominal run equals python-control's ZOH closed loop."""
    K = tuning.step_for_poles(6, 6).K
    a = tuning.assess(K, runs=4, spread=0.0, duration_s=4.0)
    plant = tuning._plant()
    sysd = control.c2d(plant, 0.01, "zoh")
    cl = control.ss(sysd.A - sysd.B @ K[None], sysd.B * K[0], sysd.C, 0, 0.01)
    t = np.arange(401) * 0.01
    y = 0.05 * np.asarray(control.step_response(cl, t).outputs).reshape(-1)
    info = control.step_info(y, t)
    assert a.nominal.overshoot_pct == pytest.approx(info["Overshoot"], abs=1e-6)
    assert a.nominal.settling_time_s == pytest.approx(info["SettlingTime"], abs=1e-9)
    assert a.accurate_fraction == 1.0 and a.fell_fraction == 0.0
    assert a.median_abs_error < 1e-6
    assert np.allclose(a.result.x, y, atol=1e-9)  # the nominal run is kept
    row = a.row("design")
    assert row.startswith("design") and "100%" in row
    assert len(row) == len(tuning.Assessment.HEADER)


def test_assess_reports_a_fall():
    K = tuning.step_for_poles(6, 6).K
    a = tuning.assess(K, runs=3, rate_hz=10.0, duration_s=10.0)  # spectral radius 1.056
    assert a.fell_nominal and a.fell_fraction > 0
    assert "fell off the beam" in a.row("10 Hz")
    assert len(a.row("10 Hz")) == len(tuning.Assessment.HEADER)
    with pytest.raises(ValueError, match="runs"):
        tuning.assess(K, runs=0)
    with pytest.raises(ValueError, match="tolerance"):
        tuning.assess(K, tolerance=0)


# --- issue 10: the tuner never shows a number that is not true ---------------------------------


def _true_settling(poles, t_end=40.0):
    """Independent: python-control's step response of the continuous loop, 0.1 ms grid."""
    K = np.asarray(control.place(EQ7.A, EQ7.B, poles)).ravel()
    cl = control.ss(A7 - B7 @ K[None], B7 * K[0], [[1.0, 0, 0, 0]], 0)
    t = np.linspace(0, t_end, int(t_end * 10000) + 1)
    y = np.asarray(control.step_response(cl, t).outputs).ravel()
    return control.step_info(y, t, yfinal=1.0)["SettlingTime"]


def test_slow_design_record_follows_the_design():
    poles = (-0.5 + 0.5j, -0.5 - 0.5j, -20, -60)
    truth = _true_settling(poles)
    assert truth == pytest.approx(8.50, abs=0.01)
    s = tuning.step_for_poles(0.5, 0.5, sys=EQ7)
    assert s.time[-1] >= 1.5 * truth - 0.5 and s.metrics.settled
    assert s.metrics.settling_time_s == pytest.approx(truth, abs=2e-3)
    assert s.metrics.steady_state_error == pytest.approx(0.0, abs=1e-9)
    v = tuning.evaluate_specs(s)
    assert "8.50" in v.summary() and "-25" not in v.summary()


def test_short_record_says_it_did_not_settle():
    s = tuning.step_for_poles(0.5, 0.5, sys=EQ7, horizon_s=3.0)
    # the old tuner reported "settling 2.936 s, steady state -25 %" from this record
    assert not s.metrics.settled and np.isnan(s.metrics.settling_time_s)
    assert s.metrics.steady_state_error == pytest.approx(0.0, abs=1e-9)   # the DC gain's truth
    text = tuning.evaluate_specs(s).summary()
    assert "did not settle within 3.0 s" in text and "2.936" not in text and "-25" not in text
    assert not tuning.evaluate_specs(s).passed


def test_settled_inside_the_record_but_not_for_good():
    """A record that ends while the response is briefly inside the band is not 'settled'."""
    # ζ small: the response crosses into the band and out again long after 3 s
    s = tuning.step_for_poles(0.3, 3.0, sys=EQ7, horizon_s=3.0)
    assert not s.metrics.settled
    assert "did not settle within 3.0 s" in tuning.evaluate_specs(s).summary()


def test_grid_is_exact_on_a_fine_grid():
    """step_on_grid agrees with control.step_response to rounding, also at 0.1 ms."""
    K = np.asarray(control.place(A7, B7, [-5 + 5j, -5 - 5j, -20, -60])).ravel()
    t = np.linspace(0, 3, 30001)
    s = tuning.step_for_gains(K, sys=EQ7, horizon_s=3, samples=30001)
    cl = control.ss(A7 - B7 @ K[None], B7 * K[0], [[1.0, 0, 0, 0]], 0)
    ref = 0.05 * np.asarray(control.step_response(cl, t).outputs).ravel()
    assert np.max(np.abs(s.position - ref)) < 1e-12
    assert s.metrics.settling_time_s == pytest.approx(0.9107, abs=2e-4)   # docs/report-claims.md


def test_design_specs_add_the_voltage_limit():
    v = tuning.evaluate_specs(tuning.step_for_poles(6, 6), tuning.DESIGN_SPECS)
    assert v.passed and "(<= 6.0 V)" in v.summary()
    fast = tuning.step_for_poles(12, 8, fast=(-60, -100))
    v = tuning.evaluate_specs(fast, tuning.DESIGN_SPECS)
    assert fast.metrics.peak_control_V > 6 and not v.meets_control and not v.passed
    with pytest.raises(ValueError, match="control_limit_V"):
        tuning.Specs(control_limit_V=-1.0)


def test_robustness_marks_are_readable_and_progress_label_fits():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bblab.teach.robustness import _Progress

    m = tuning.robustness_map([8.0, 14.0], [0.3, 0.64], runs=2, duration_s=2.0, progress=None)
    ax = m.plot(mark={"−6±6j design": (13.9, 0.64)})
    (label,) = [t for t in ax.texts if t.get_text() == "−6±6j design"]
    # issue 10: white text was unreadable on the map's yellow cells; black on a white box is not
    assert matplotlib.colors.to_rgb(label.get_color()) == (0.0, 0.0, 0.0)
    assert label.get_bbox_patch() is not None
    assert matplotlib.colors.to_rgb(label.get_bbox_patch().get_facecolor()) == (1.0, 1.0, 1.0)
    plt.close("all")
    bar = _Progress(3, "widget", "robustness map").bar
    assert bar.description == "robustness map" and bar.style.description_width == "initial"
