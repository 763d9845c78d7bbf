"""Tests for bblab.fit: friction, deadzone and backlash explain the report's experimental step."""

import numpy as np
import pytest

from bblab import fit


@pytest.fixture(scope="module")
def fitted_run():
    return fit.FITTED.simulate()


def test_fitted_values_reproduce_their_metrics(fitted_run):
    m = fitted_run.metrics
    for k, v in fit.FITTED.achieved.items():
        assert getattr(m, k) == pytest.approx(v, abs=1e-9)
    assert not fitted_run.fell


def test_fitted_step_is_near_the_report(fitted_run):
    """Report §IV: 2.9 s settling, 40 % overshoot, −16 % steady-state error; motor under 8 V."""
    m = fitted_run.metrics
    assert m.settling_time_s == pytest.approx(2.9, abs=0.3)
    assert m.overshoot_pct == pytest.approx(40.0, abs=2.5)
    assert m.steady_state_error == pytest.approx(-0.16, abs=0.01)
    assert np.max(np.abs(fitted_run.control)) < 8.0
    f = fit.FITTED
    assert 0 < f.coulomb_m_s2 <= f.static_m_s2 and f.deadzone_V > 0 and f.backlash_rad > 0


def test_without_the_effects_the_simulation_cannot_explain_the_experiment():
    m = fit.evaluate([0.0, 1.0, 0.0, 0.0])
    assert m["overshoot_pct"][0] < 5.0
    assert abs(m["steady_state_error"][0]) < 0.01
    assert m["settling_time_s"][0] < 1.0


def test_fit_runs_and_improves():
    base = fit._cost(fit.evaluate([0.0, 1.0, 0.0, 0.0]), fit.REPORT_TARGETS)[0]
    r = fit.fit_experiment(maxiter=1, popsize=3, polish=False, seed=1)
    lo, hi = np.array(fit.BOUNDS).T
    x = [r.coulomb_m_s2, r.static_m_s2 / max(r.coulomb_m_s2, 1e-300), r.deadzone_V, r.backlash_rad]
    assert np.all(np.array(x)[[0, 2, 3]] >= lo[[0, 2, 3]]) and np.all(
        np.array(x)[[0, 2, 3]] <= hi[[0, 2, 3]]
    )
    assert r.cost < base
    assert r.nfev > 0
