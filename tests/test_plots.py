"""Tests for bblab.plots: geometry of the rig drawing, the Fig. 4 blocks, units on every axis.

Positions are checked against the conventions of ../notes (PING at x = −0.5 m, beam ±0.5 m,
θ > 0 lowers the +x end) computed here by hand, not read back from the code.
"""

import math
import re

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest

from bblab import plots

UNIT = re.compile(r"\((m|s|V|1/s|rad/s|rad)\)$")


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def test_rig_geometry():
    x, th = 0.2, 8.0
    ax = plots.draw_rig(x=x, theta_deg=th)
    art = ax.rig_artists
    t = math.radians(th)
    # beam ends: ±0.5 m along the beam, the +x end lower for θ > 0
    xy = np.asarray(art["beam"].get_xy())
    assert xy[:, 0].max() == pytest.approx(0.5 * math.cos(t), abs=0.01)
    right = xy[np.argmax(xy[:, 0]), 1]
    left = xy[np.argmin(xy[:, 0]), 1]
    assert right < left
    assert right == pytest.approx(-0.5 * math.sin(t), abs=0.02)
    # spool: hub centre l = 14.6 mm above the beam at distance x along it
    cx, cy = art["spool"].center
    l_roll = 0.0146
    assert cx == pytest.approx(x * math.cos(t) + l_roll * math.sin(t), abs=1e-6)
    assert cy == pytest.approx(-x * math.sin(t) + l_roll * math.cos(t), abs=1e-6)
    # PING at the -x end of the beam
    px = art["ping"].get_x() + 0.5 * art["ping"].get_width()
    assert px == pytest.approx(-0.5 * math.cos(t), abs=0.04)
    assert px < xy[:, 0].min() + 0.02
    assert UNIT.search(ax.get_xlabel()) and UNIT.search(ax.get_ylabel())
    texts = " ".join(tx.get_text() for tx in ax.texts)
    for word in ("PING", "SCA100T", "187.68", "Arduino"):
        assert word in texts


def test_rig_bad_input():
    with pytest.raises(ValueError, match="x = 0.7 is out of range"):
        plots.draw_rig(x=0.7)
    with pytest.raises(ValueError, match="theta_deg = 45"):
        plots.draw_rig(theta_deg=45)


def test_block_diagram_has_the_fig4_blocks():
    ax = plots.draw_block_diagram()
    assert ax.block_labels == ["N̄", "Σ", "ẋ = A x + B u", "C", "K"]
    texts = [t.get_text() for t in ax.texts]
    assert "−" in texts and "+" in texts          # K x is subtracted
    assert any("u (V)" in t for t in texts) and any("r (m)" in t for t in texts)


def test_pole_zero_plots_the_poles():
    p = [0, 0, 0, -116.04, -5 + 5j, -5 - 5j]
    ax = plots.pole_zero(p, zeros=[-3.0])
    xs, ys = ax.lines[0].get_data()
    np.testing.assert_allclose(xs, np.real(p))
    np.testing.assert_allclose(ys, np.imag(p))
    zx, _ = ax.lines[1].get_data()
    assert zx.tolist() == [-3.0]
    assert UNIT.search(ax.get_xlabel()) and UNIT.search(ax.get_ylabel())


def test_step_and_control_plots():
    t = np.linspace(0, 2, 5)
    ax = plots.step_plot(t, 0.05 * (1 - np.exp(-t)), reference=0.05, label="x")
    assert UNIT.search(ax.get_xlabel()) and UNIT.search(ax.get_ylabel())
    band = ax.patches[0]
    ys = band.get_path().transformed(band.get_patch_transform()).vertices[:, 1]
    lo, hi = ys.min(), ys.max()
    assert lo == pytest.approx(0.049) and hi == pytest.approx(0.051)
    ax = plots.control_plot(t, [0.0, 5.0, 1.0, 0.0, 0.0])
    assert [ln.get_ydata()[0] for ln in ax.lines[1:]] == [-12.0, 12.0]
    assert UNIT.search(ax.get_ylabel())
    ax = plots.control_plot(t, [0.0, 0.5, 0.1, 0.0, 0.0])   # far below 12 V: no limit lines
    assert len(ax.lines) == 1


def test_root_locus_and_fit_plot():
    from bblab import identify, model, rootlocus

    rl = rootlocus.p_control(model.linear(), np.logspace(-3, 1, 20))
    ax = plots.root_locus(rl)
    assert len(ax.lines) >= 4
    assert UNIT.search(ax.get_xlabel())
    log = identify.RunLog(np.arange(20) * 0.01, np.zeros(20), np.zeros(20), np.zeros(20),
                          np.zeros(20))
    fit = identify.FitResult({}, {}, np.zeros((1, 1)), (), {}, 20, 18,
                             {"angle": np.zeros(20), "position": np.zeros(20)}, True)
    axes = plots.fit_plot(log, fit, fit)
    assert len(axes) == 2
    assert all(UNIT.search(a.get_ylabel()) for a in axes)
    assert UNIT.search(axes[-1].get_xlabel())
