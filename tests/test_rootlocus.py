"""Tests for bblab.rootlocus, against independent polynomial roots and eigenvalues."""

import matplotlib
import numpy as np
import pytest

from bblab import design, model, rootlocus

matplotlib.use("Agg")

SYS = model.linear()
K2 = design.place(SYS, [-6 + 6j, -6 - 6j, -20, -60]).K


def test_p_control_never_stabilises():
    gains = np.logspace(-4, 4, 81)
    rl = rootlocus.p_control(SYS, gains)
    assert rl.loci.shape == (81, 4)
    np.testing.assert_array_equal(rl.gains, gains)
    assert not rl.stable.any()
    a, p, b = SYS.A[1, 2], -SYS.A[3, 3], SYS.B[3, 0]
    for k, row in zip(gains[::10], rl.loci[::10]):
        # independent: roots of s^4 + p s^3 + k a b (no s^2, s terms: Routh says unstable)
        ref = np.roots([1, p, 0, 0, k * a * b])
        np.testing.assert_allclose(np.sort_complex(row), np.sort_complex(ref), rtol=1e-6, atol=1e-6)
        assert np.sum(ref.real > 0) == 2  # two branches into the right half plane
    np.testing.assert_allclose(np.sort(rl.open_loop_poles.real), [-p, 0, 0, 0], atol=1e-6)


def test_pole_zero_data_unpacking_trap():
    import control

    data = control.root_locus_map(SYS, [1.0, 2.0])
    first, _second = data  # unpacks to (poles, zeros) in 0.10, not (loci, gains)
    assert np.shape(first) == (4,)
    rl = rootlocus.p_control(SYS, [1.0, 2.0])
    assert rl.loci.shape == (2, 4) and rl.gains.tolist() == [1.0, 2.0]


def test_gain_scan_matches_eigenvalues():
    values = K2[3] * np.array([-2.0, 0.0, 1.0, 5.0])
    rl = rootlocus.gain_scan(SYS, K2, 3, values)
    for k, row in zip(values, rl.loci):
        Kk = K2.copy()
        Kk[3] = k
        ev = np.linalg.eigvals(SYS.A - SYS.B @ Kk[None])
        np.testing.assert_allclose(np.sort_complex(row), np.sort_complex(ev), rtol=1e-5, atol=1e-6)
    assert rl.stable[2]
    default = rootlocus.gain_scan(SYS, K2, 0)
    assert default.gains.size == 401 and "x" in default.label
    with pytest.raises(ValueError, match="index"):
        rootlocus.gain_scan(SYS, K2, 4)


@pytest.mark.parametrize("index", [0, 1, 3])
def test_stability_interval_boundaries(index):
    lo, hi = rootlocus.stability_interval(SYS, K2, index)
    assert lo < K2[index] < hi

    def maxre(k):
        Kk = K2.copy()
        Kk[index] = k
        return np.max(np.linalg.eigvals(SYS.A - SYS.B @ Kk[None]).real)

    for edge in (lo, hi):
        if np.isfinite(edge) and abs(edge) > 1e-9:
            d = 1e-3 * abs(edge)
            assert (maxre(edge - d) < 0) != (maxre(edge + d) < 0)
    # the report's final angle gain 5 is inside K[2]'s range; its theta_dot gain -0.1 is outside K[3]'s
    lo2, hi2 = rootlocus.stability_interval(SYS, K2, 2)
    assert lo2 < 5.0 < hi2
    lo3, hi3 = rootlocus.stability_interval(SYS, K2, 3)
    assert not lo3 < -0.1 < hi3


def test_plot():
    rl = rootlocus.p_control(SYS, np.logspace(-2, 2, 20))
    cp = rl.plot()
    assert cp is not None
    with pytest.raises(ValueError, match="not stabilising"):
        rootlocus.stability_interval(SYS, -K2, 0)
