"""Tests for bblab.teach.player: matplotlib's JS player with a fixed id and palette PNG frames."""

import re

import matplotlib

matplotlib.use("Agg")

import pytest
from matplotlib.animation import FuncAnimation
from matplotlib.figure import Figure

from bblab.teach import player


def _animation():
    fig = Figure(figsize=(2.0, 1.0))
    ax = fig.subplots()
    ax.set_xlim(0, 3)
    (dot,) = ax.plot([0], [0], "o")
    anim = FuncAnimation(fig, lambda i: dot.set_data([i], [0]), frames=3, interval=250)
    anim._draw_was_started = True
    return fig, anim


def test_player_has_the_key_as_id_and_palette_frames():
    fig, anim = _animation()
    frames = player.PaletteFrames(fig, dpi=40, colors=8)
    html = player.jshtml(anim, 4, frames, "ab" * 16)
    assert set(re.findall(r"_anim_img([0-9a-f]+)", html)) == {"ab" * 16}
    pngs = player.embedded_frames(html)
    assert len(pngs) == 3 and len(set(pngs)) == 3      # the dot moves: three different frames
    assert all(p[25] == 3 for p in pngs)               # IHDR colour type 3: a palette PNG
    assert not any(b"Software" in p for p in pngs)


@pytest.mark.parametrize("key", ["xyz", "AB" * 16, "ab" * 15, None])
def test_bad_key(key):
    fig, anim = _animation()
    with pytest.raises(ValueError, match=r"key = .* is not allowed; allowed: 32 hexadecimal"):
        player.jshtml(anim, 4, player.PaletteFrames(fig, 40), key)
