"""Tests for bblab.teach.player: matplotlib's JS player with a fixed id and palette PNG frames."""

import re

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.figure import Figure

from bblab.teach import player


def _animation():
    fig = Figure(figsize=(2.0, 1.0))
    ax = fig.subplots()
    ax.set_xlim(-1, 3)
    (dot,) = ax.plot([0], [0], "o")
    return fig, lambda i: dot.set_data([i], [0]), dot


def test_player_has_the_key_as_id_and_palette_frames():
    fig, draw, _ = _animation()
    frames = player.PaletteFrames(fig, dpi=40, colors=8)
    html = player.jshtml(draw, 3, 4, frames, "ab" * 16)
    assert set(re.findall(r"_anim_img([0-9a-f]+)", html)) == {"ab" * 16}
    pngs = player.embedded_frames(html)
    assert len(pngs) == 3 and len(set(pngs)) == 3      # the dot moves: three different frames
    assert all(p[25] == 3 for p in pngs)               # IHDR colour type 3: a palette PNG
    assert not any(b"Software" in p for p in pngs)


@pytest.mark.parametrize("key", ["xyz", "AB" * 16, "ab" * 15, None])
def test_bad_key(key):
    fig, draw, _ = _animation()
    with pytest.raises(ValueError, match=r"key = .* is not allowed; allowed: 32 hexadecimal"):
        player.jshtml(draw, 3, 4, player.PaletteFrames(fig, 40), key)


def test_blitted_frames_are_the_full_redraws():
    """Only the dot moves and nothing static lies over it: drawing it over a copy of the
    background gives the very pixels of drawing the whole figure (savefig) each frame."""
    full_fig, full_draw, _ = _animation()
    blit_fig, blit_draw, dot = _animation()
    full = player.PaletteFrames(full_fig, dpi=60)
    blit = player.PaletteFrames(blit_fig, dpi=60, moving=[dot])
    for i in range(3):
        full_draw(i)
        blit_draw(i)
        a, b = np.asarray(full._rgb()), np.asarray(blit._rgb())
        assert a.shape == b.shape == (60, 120, 3)
        assert np.array_equal(a, b), f"frame {i}: {np.count_nonzero(np.any(a != b, axis=2))} pixels differ"
    assert full.png() == blit.png()
