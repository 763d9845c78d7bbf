"""Issue 12, item 4 (the notebook suite): one animation cell, the player built by blitting
against the whole figure drawn for every frame, measured side by side in one run.

The animations of notebooks 06, 08 and 09 were the slowest cells of the suite after the FIL
cells (4-5 s each on a loaded machine). ``bblab.plots.animate`` now draws the static figure once
and each frame only what moves (``bblab.teach.player.PaletteFrames(moving=...)``).

1. ``plots.animate(run).to_html()`` as a notebook cell runs it, for notebook 06's Fig. 8 step
   (4 s at 10 fps: 41 frames), with the blitting renderer;
2. baseline: the same animation, its frames rendered as before, the whole figure by
   ``savefig`` for each frame (``PaletteFrames`` without ``moving``).

The two alternate, ``--repeat`` times each; the figure is the ratio of the medians, baseline /
blitting (target: >= 2x: the cell at least halved). The frames of both are compared pixel by pixel (printed: how many
differ, as a share of all pixels; text and antialiased edges may move by a pixel).

Run: ``python benchmarks/bench_animation.py [--repeat 5] [--json]`` (about half a minute). Exit
code 1 when the target is missed.
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import sys
import time

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from bblab import design, model, plots, simulate  # noqa: E402
from bblab.teach import player  # noqa: E402


def _animation(run, blit):
    a = plots.animate(run, fps=10)
    if not blit:
        a._frames = player.PaletteFrames(a.figure, a.dpi)   # the whole figure per frame
    return a


def _time(run, blit):
    t0 = time.perf_counter()
    a = _animation(run, blit)
    a.to_html()
    return time.perf_counter() - t0, a


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    d = design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60])
    run = simulate.simulate(d, duration_s=4.0, nonlinear=True, saturation_V=12.0)
    _time(run, True)                     # warm-up: imports, fonts, caches
    blit, full = [], []
    for _ in range(args.repeat):
        t, a_blit = _time(run, True)
        blit.append(t)
        t, a_full = _time(run, False)
        full.append(t)
    pix = [np.asarray(Image.open(io.BytesIO(p)).convert("RGB")) for p in a_blit.frames()]
    ref = [np.asarray(Image.open(io.BytesIO(p)).convert("RGB")) for p in a_full.frames()]
    differ = float(np.mean([np.mean(np.any(p != r, axis=2)) for p, r in zip(pix, ref)]))
    out = {"frames": len(a_blit), "blit_s": statistics.median(blit),
           "full_redraw_s": statistics.median(full), "repeat": args.repeat,
           "pixels_differing": differ}
    out["ratio"] = out["full_redraw_s"] / out["blit_s"]
    out["met"] = out["ratio"] >= 2.0
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"animation of {out['frames']} frames (notebook 06's Fig. 8 step), median of "
              f"{args.repeat}, alternately:")
        print(f"  blitting {out['blit_s']:.2f} s, whole figure per frame {out['full_redraw_s']:.2f} s:"
              f" ratio {out['ratio']:.1f}x (target >= 2x)")
        print(f"  pixels that differ between the two players' frames: {100 * differ:.2f} % "
              "(the palette of each is fitted to its own first frame)")
    return 0 if out["met"] else 1


if __name__ == "__main__":
    sys.exit(main())
