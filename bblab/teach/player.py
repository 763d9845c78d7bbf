# player.py - matplotlib's JavaScript animation player, made reproducible for stored outputs
"""matplotlib's JavaScript player (:meth:`matplotlib.animation.Animation.to_jshtml`), with
output that can be stored in a notebook and compared by nbval.

* The player's element id, a random uuid in matplotlib, is a key the caller derives from
  what the frames show, so the same data gives the same HTML.
* The frames are palette PNGs (at most 48 colours, from frame 0, so colours do not flicker;
  about a quarter of the bytes of full-colour PNGs of a line drawing) without the
  ``Software`` chunk that names matplotlib's version.

The PNG bytes still depend on the renderer and the zlib that wrote them, as every stored
figure does; ``notebooks/nbval-sanitize.cfg`` has nbval compare the player without them (as
nbval skips ``image/png``), so the element id, the frame count, the interval and the text
summary are what it checks.
"""

from __future__ import annotations

import base64
import io
import re
import tempfile
from pathlib import Path

__all__ = ["PaletteFrames", "embedded_frames", "jshtml"]

#: The base64 of one embedded frame, as matplotlib writes it (lines joined by ``\`` newline).
_FRAME = re.compile(r'data:image/png;base64,((?:[A-Za-z0-9+/=]|\\\n)+)"')


class PaletteFrames:
    """Render a figure's current state as a small PNG: one palette for every frame.

    Parameters
    ----------
    figure : matplotlib.figure.Figure
        Its layout should be fixed (layout engine ``"none"``) when ``moving`` is given.
    dpi : int
        Resolution (dots per inch).
    colors : int
        Palette size, 2 ≤ colors ≤ 256.
    moving : list of matplotlib.artist.Artist, optional
        What changes from frame to frame (artists or whole axes), in the order to draw them.
        Given, the figure gets an Agg canvas at ``dpi``; the rest of it is drawn once, as the
        background, and each frame draws only these over a copy of it (blitting): several
        times faster than drawing the whole figure with its tick labels for every frame,
        and the same picture as long as nothing that stays put is drawn over something that
        moves (include such an artist in ``moving``, after what it covers).
    """

    def __init__(self, figure, dpi, colors=48, moving=None):
        self.figure, self.dpi, self.colors = figure, int(dpi), int(colors)
        self.palette = None
        self.moving = None if moving is None else list(moving)
        self._canvas = self._background = None
        if self.moving is not None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            figure.set_dpi(self.dpi)
            figure.set_facecolor("white")
            self._canvas = FigureCanvasAgg(figure)

    def _rgb(self):
        from PIL import Image

        if self.moving is None:
            buf = io.BytesIO()
            self.figure.savefig(buf, format="png", dpi=self.dpi, facecolor="white",
                                metadata={"Software": None})
            return Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
        canvas = self._canvas
        if self._background is None:
            shown = [a.get_visible() for a in self.moving]
            for a in self.moving:
                a.set_visible(False)
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.figure.bbox)
            for a, v in zip(self.moving, shown):
                a.set_visible(v)
        canvas.restore_region(self._background)
        renderer = canvas.get_renderer()
        for a in self.moving:
            if a.get_visible():
                a.draw(renderer)
        w, h = canvas.get_width_height()
        return Image.frombuffer("RGBA", (w, h), canvas.buffer_rgba(), "raw", "RGBA", 0,
                                1).convert("RGB")

    def png(self):
        """The figure as drawn now (bytes); the first call fixes the palette.

        Returns
        -------
        bytes
        """
        from PIL import Image

        img = self._rgb()
        if self.palette is None:
            self.palette = img.quantize(colors=self.colors, method=Image.Quantize.MEDIANCUT,
                                        dither=Image.Dither.NONE)
        out = io.BytesIO()
        img.quantize(palette=self.palette, dither=Image.Dither.NONE).save(out, format="png",
                                                                          optimize=True)
        return out.getvalue()


def jshtml(draw, n, fps, frames, key):
    """matplotlib's JavaScript player of ``n`` frames, ``draw(i)`` then ``frames.png()`` each,
    with id ``key``.

    Parameters
    ----------
    draw : callable
        ``draw(i)`` sets the figure up for frame ``i`` (0 ≤ i < n).
    n : int
        Number of frames.
    fps : float
        Frames per second of the player.
    frames : PaletteFrames
        Renders each frame as it is drawn.
    key : str
        The element id: 32 hexadecimal digits, derived from what the frames show.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        ``key`` is not 32 hexadecimal digits.
    RuntimeError
        matplotlib's player template changed so that its id or frames cannot be found.
    """
    from matplotlib.animation import HTMLWriter

    if not re.fullmatch(r"[0-9a-f]{32}", str(key)):
        raise ValueError(f"key = {key!r} is not allowed; allowed: 32 hexadecimal digits")

    class _Writer(HTMLWriter):
        def grab_frame(self, **savefig_kwargs):   # the frame just drawn, as a palette PNG
            self._saved_frames.append(base64.encodebytes(frames.png()).decode("ascii"))

    # the writer alone, not Animation.save: that redraws the whole figure once more per
    # frame (canvas.draw_idle) besides the frame that is kept
    writer = _Writer(fps=fps, embed_frames=True, default_mode="loop")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp, "animation.html")
        with writer.saving(frames.figure, str(out), frames.dpi):
            for i in range(n):
                draw(i)
                writer.grab_frame()
        html = out.read_text(encoding="utf-8")
    ids = set(re.findall(r'id="_anim_img([0-9a-f]{32})"', html))
    if len(ids) != 1 or not _FRAME.search(html):   # pragma: no cover - a new matplotlib
        raise RuntimeError("matplotlib's HTML player changed: cannot find its element id or "
                           "its frames")
    return html.replace(ids.pop(), key)


def embedded_frames(html):
    """The PNG frames embedded in a player (list of bytes).

    Examples
    --------
    >>> embedded_frames('frames[0] = "data:image/png;base64,iVBO\\\\\\nRw=="')
    [b'\\x89PNG']
    """
    return [base64.b64decode(f.replace("\\\n", "")) for f in _FRAME.findall(html)]
