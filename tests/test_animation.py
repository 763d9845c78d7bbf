"""Tests for bblab.plots.animate (bblab.teach.animation): geometry, cursor, player, bad input.

The geometry is checked against the conventions of the rig computed here by hand, not read
back from the code: θ > 0 lowers the +x end, the beam (1 m) turns about the shaft at the
origin with its top face through it, the spool's hub (l = 14.6 mm, the report's rolling
radius) rests on that face, and rolling without slip turns the spool by −x/l against the beam.
"""

import base64
import importlib.util
import json
import math
import os
import re
import subprocess
import sys
import types
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from nbval.plugin import get_sanitize_patterns

from bblab import plots
from bblab.simulate.result import SimResult

ROOT = Path(__file__).resolve().parent.parent
L_ROLL = 0.0146          # m, §II: "effective rolling radius was 1.46 cm"
BEAM_LENGTH = 1.0        # m, the parameter set's geometry
FLANGE_RADIUS = 0.0391   # m, half the assumed web outer diameter 78.2 mm
EXAMPLE_LOG = ROOT / "bblab" / "data" / "logs" / "simulated-rig-session-steps.csv"


def _run(n=201, duration=2.0):
    """x, θ linear in t (so interpolation between samples is exact), r steps at 1 s."""
    t = np.linspace(0.0, duration, n)
    x = -0.05 + 0.1 * t
    th = 0.3 - 0.25 * t
    r = np.where(t < 1.0, 0.0, 0.04)
    return SimResult(t, np.column_stack([x, 0.1 + 0 * t, th, -0.25 + 0 * t]), 0 * t, r,
                     meta={"source": "simulation"})


@pytest.fixture(scope="module")
def anim():
    return plots.animate(_run(), fps=5, dpi=40)


def _beam_axis(poly_xy):
    """Centre line of the drawn beam: the midpoints of its two short (end) edges."""
    v = np.asarray(poly_xy, dtype=float)[:4]
    order = np.argsort(v[:, 0])
    left, right = v[order[:2]].mean(axis=0), v[order[2:]].mean(axis=0)
    return left, right


def test_frames_are_at_the_right_times_and_states(anim):
    assert len(anim) == 11   # 2 s at 5 fps, real time: 0, 0.2, ..., 2.0 s
    np.testing.assert_allclose(anim.time, np.arange(11) * 0.2, atol=1e-12)
    np.testing.assert_allclose(anim.x, -0.05 + 0.1 * anim.time, atol=1e-12)
    np.testing.assert_allclose(anim.theta, 0.3 - 0.25 * anim.time, atol=1e-12)


@pytest.mark.parametrize("i", [0, 3, 10])
def test_beam_turns_by_theta_and_the_spool_sits_at_x(anim, i):
    anim.draw_frame(i)
    art = anim.artists
    th, x = 0.3 - 0.25 * 0.2 * i, -0.05 + 0.1 * 0.2 * i
    u = np.array([math.cos(th), -math.sin(th)])     # along the beam, toward +x
    n = np.array([math.sin(th), math.cos(th)])      # the beam's upward normal
    left, right = _beam_axis(art["beam"].get_xy())
    # the beam's end-to-end angle below the horizontal is θ, its length 1 m
    assert math.atan2(-(right - left)[1], (right - left)[0]) == pytest.approx(th, abs=1e-9)
    assert np.linalg.norm(right - left) == pytest.approx(BEAM_LENGTH, abs=1e-9)
    # the +x end is the lower one for θ > 0
    assert (right[1] < left[1]) == (th > 0)
    # spool centre: x along the beam, l above its top face (which runs through the shaft)
    c = np.asarray(art["spool"].center)
    assert c @ u == pytest.approx(x, abs=1e-9)
    assert c @ n == pytest.approx(L_ROLL, abs=1e-9)
    assert art["spool"].get_radius() == pytest.approx(FLANGE_RADIUS, abs=1e-9)
    assert art["hub"].get_radius() == pytest.approx(L_ROLL, abs=1e-9)
    # the same state in the magnified view, whose window is centred on the spool
    assert np.allclose(art["spool_zoom"].center, c)
    axz = anim._axes[1]
    assert np.mean(axz.get_xlim()) == pytest.approx(c[0]) and np.mean(axz.get_ylim()) == \
        pytest.approx(c[1])


def test_spool_turns_as_it_rolls(anim):
    def mark_angle(i):
        anim.draw_frame(i)
        c = np.asarray(anim.artists["spool"].center)
        m = np.array([d[0] for d in anim.artists["rim_mark"].get_data()])
        return math.atan2(*(m - c)[::-1])

    for i, j in ((0, 1), (2, 9)):
        ti, tj = 0.2 * i, 0.2 * j
        dth, dx = -0.25 * (tj - ti), 0.1 * (tj - ti)
        # picture rotation of the beam (−Δθ) plus rolling on it (−Δx/l), counter-clockwise
        expected = -dth - dx / L_ROLL
        turned = mark_angle(j) - mark_angle(i)
        assert (turned - expected + math.pi) % (2 * math.pi) - math.pi == pytest.approx(0, abs=1e-9)


def test_reference_marker_is_at_r_along_the_beam(anim):
    for i, r in ((2, 0.0), (7, 0.04)):
        anim.draw_frame(i)
        th = 0.3 - 0.25 * 0.2 * i
        u = np.array([math.cos(th), -math.sin(th)])
        n = np.array([math.sin(th), math.cos(th)])
        v = np.asarray(anim.artists["marker"].get_xy())[:3]
        apex = v[np.argmax(v @ n)]               # the tip pointing up at the beam
        assert apex @ u == pytest.approx(r, abs=1e-9)
        assert apex @ n < 0                      # below the top face


def test_time_cursor_moves_with_the_frames(anim):
    seen = []
    for i in range(len(anim)):
        anim.draw_frame(i)
        xs = anim.artists["cursor"].get_xdata()
        assert xs[0] == xs[1] == pytest.approx(0.2 * i)
        dx, dy = anim.artists["dot"].get_data()
        assert (dx[0], dy[0]) == pytest.approx((0.2 * i, 100 * (-0.05 + 0.02 * i)))
        assert anim.artists["clock"].get_text() == f"t = {0.2 * i:5.2f} s"
        seen.append(xs[0])
    assert np.all(np.diff(seen) > 0)


def test_speed_and_window_choose_the_frames():
    a = plots.animate(_run(), fps=4, speed=2.0, window=(0.5, 1.5), dpi=30)
    np.testing.assert_allclose(a.time, [0.5, 1.0, 1.5], atol=1e-12)


def test_player_html(anim):
    html = anim.to_html()
    assert html == anim._repr_html_()
    assert "new Array(11)" in html
    assert f"new Animation(frames, img_id, slider_id, {1000 // 5}" in html
    # the element id is the key of the data drawn, and no random id is left
    ids = set(re.findall(r"_anim_img([0-9a-f]+)", html))
    assert ids == {anim.key()} and len(anim.key()) == 32
    frames = anim.frames()
    assert len(frames) == 11
    assert all(f.startswith(b"\x89PNG\r\n\x1a\n") for f in frames)
    assert not any(b"Software" in f or b"atplotlib" in f for f in frames)
    assert frames[0] != frames[-1]
    assert frames[4] == anim.frame_png(4)


def test_key_follows_the_data():
    a, b = plots.animate(_run(), fps=5, dpi=30), plots.animate(_run(), fps=5, dpi=30)
    assert a.key() == b.key()
    run = _run()
    run.states[100, 0] += 1e-3
    assert plots.animate(run, fps=5, dpi=30).key() != a.key()
    assert plots.animate(_run(), fps=4, dpi=30).key() != a.key()


_SUBPROCESS = """
import sys, numpy as np
from bblab import plots
from bblab.simulate.result import SimResult
t = np.linspace(0.0, 1.0, 101)
run = SimResult(t, np.column_stack([0.1 * t, 0 * t, 0.2 - 0.3 * t, 0 * t]), 0 * t, 0.05)
sys.stdout.write(plots.animate(run, fps=4, dpi=36).to_html())
"""


def test_html_is_byte_identical_across_processes(tmp_path):
    outs = []
    for k, seed in enumerate(("0", "4242")):
        env = dict(os.environ, PYTHONHASHSEED=seed, MPLCONFIGDIR=str(tmp_path / f"mpl{k}"),
                   TZ="Pacific/Auckland" if k else "UTC", LC_ALL="C")
        env.pop("MPLBACKEND", None)
        outs.append(subprocess.run([sys.executable, "-c", _SUBPROCESS], env=env, cwd=tmp_path,
                                   capture_output=True, check=True, timeout=600).stdout)
    assert outs[0] == outs[1] and b"new Array(5)" in outs[0]


def test_nbval_sanitizer_leaves_out_only_the_frames(anim):
    cfg = (ROOT / "notebooks" / "nbval-sanitize.cfg").read_text(encoding="utf-8")
    patterns = get_sanitize_patterns(cfg)
    assert patterns
    html = anim.to_html()
    clean = html
    for regex, replace in patterns:
        clean = re.sub(regex, replace, clean)
    assert clean.count("data:image/png;base64,<frame>\"") == len(anim)
    assert "iVBOR" not in clean                      # no PNG data left
    assert anim.key() in clean and "new Array(11)" in clean
    # nothing but the frames went: put them back and the player is whole again
    frames = iter(re.findall(r"data:image/png;base64,((?:[A-Za-z0-9+/=]|\\\n)+)\"", html))
    assert re.sub("<frame>", lambda _: next(frames), clean) == html


def test_conftest_gives_nbval_the_sanitize_file():
    spec = importlib.util.spec_from_file_location("nb_conftest", ROOT / "notebooks" / "conftest.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    cfg = types.SimpleNamespace(option=types.SimpleNamespace(nbval_sanitize_with=None,
                                                             sanitize_with=None))
    mod.pytest_configure(cfg)
    assert Path(cfg.option.nbval_sanitize_with) == ROOT / "notebooks" / "nbval-sanitize.cfg"
    mine = types.SimpleNamespace(option=types.SimpleNamespace(nbval_sanitize_with="mine.cfg",
                                                              sanitize_with=None))
    mod.pytest_configure(mine)
    assert mine.option.nbval_sanitize_with == "mine.cfg"


def test_replays_a_rig_log():
    a = plots.animate(EXAMPLE_LOG, fps=2, dpi=30)
    meta = json.loads(EXAMPLE_LOG.with_suffix(".json").read_text(encoding="utf-8"))
    assert meta["simulated"] is True
    assert a.title.startswith("SIMULATED rig")    # a simulated log never passes for a real one
    log = types.SimpleNamespace(path=EXAMPLE_LOG)  # a RunLog (rig.last_log) has .path
    assert plots.animate(log, fps=2, dpi=30).key() == a.key()
    assert a.time[0] >= 0 and len(a) == int(math.floor((a.time[-1] - a.time[0]) * 2 + 1e-9)) + 1


def test_repr_is_a_fixed_precision_summary(anim):
    assert repr(anim) == ("BeamAnimation(11 frames at 5 fps, t = 0.00–2.00 s at 1× speed; "
                          "x -0.0500 → +0.1500 m, |θ| ≤ 0.300 rad)")


# --- bad input ----------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [[1, 2, 3], {"time": [0, 1]}, 42, None])
def test_wrong_type(bad):
    with pytest.raises(TypeError, match=r"result_or_log is a \w+; allowed: a SimResult"):
        plots.animate(bad)


def test_not_a_log(tmp_path):
    with pytest.raises(ValueError, match=r"result_or_log = .*x\.json' is not a rig log; allowed"):
        plots.animate(tmp_path / "x.json")


@pytest.mark.parametrize("n", [0, 1])
def test_empty_result(n):
    run = SimResult(np.zeros(n), np.zeros((n, 4)), np.zeros(n), 0.0)
    with pytest.raises(ValueError, match=rf"result_or_log has {n} samples; allowed: at least 2"):
        plots.animate(run)


def test_non_finite_state():
    run = _run()
    run.states[5, 2] = np.nan
    with pytest.raises(ValueError, match=r"theta_rad = nan at sample 5; allowed: finite"):
        plots.animate(run)


@pytest.mark.parametrize("fps", [0, 0.5, 31, 1000, float("nan"), True])
def test_fps_out_of_range(fps):
    with pytest.raises(ValueError, match=r"fps = .* is out of range; allowed: 1 ≤ fps ≤ 30 "
                                         r"\(frames per second\)"):
        plots.animate(_run(), fps=fps)


def test_fps_not_a_number():
    with pytest.raises(TypeError, match=r"fps = 'fast' is not a number; allowed: 1 ≤ fps ≤ 30"):
        plots.animate(_run(), fps="fast")


@pytest.mark.parametrize(("kw", "message"), [
    ({"speed": 0}, r"speed = 0 is out of range; allowed: 0.05 ≤ speed ≤ 20"),
    ({"dpi": 10}, r"dpi = 10 is out of range; allowed: 30 ≤ dpi ≤ 150 \(dots per inch\)"),
    ({"window": (1.5, 1.0)},
     r"window = \(1.5, 1\) is out of range; allowed: 0 ≤ start < end ≤ 2"),
    ({"window": (0.0, 9.0)}, r"window = \(0, 9\) is out of range"),
    ({"max_frames": 1}, r"max_frames = 1 is out of range; allowed: 2 ≤ max_frames ≤ 1000"),
    ({"fps": 30, "max_frames": 20},
     r"would have 61 frames \(2.00 s of the run at 30 fps and 1× speed\); allowed: at most "
     r"max_frames = 20\. Raise speed, lower fps, or pass a shorter window"),
])
def test_bad_settings(kw, message):
    with pytest.raises(ValueError, match=message):
        plots.animate(_run(), **kw)


def test_window_not_a_pair():
    with pytest.raises(TypeError, match=r"window = 3 is not a \(start, end\) pair"):
        plots.animate(_run(), window=3)


def test_frame_data_roundtrip(anim):
    # the base64 in the page decodes to the very PNGs: nothing is cut by the line splitting
    html = anim.to_html()
    first = re.search(r"frames\[0\] = \"data:image/png;base64,((?:[A-Za-z0-9+/=]|\\\n)+)\"", html)
    assert base64.b64decode(first.group(1).replace("\\\n", "")) == anim.frames()[0]
