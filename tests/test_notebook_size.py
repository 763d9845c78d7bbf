"""Stored notebooks stay small (issue 13, item 5: "under 1 MB per notebook").

- every ``notebooks/*.ipynb`` file is under 1 MB (10⁶ bytes) as stored;
- every stored animation player (``bblab.plots.animate``) is under 450 kB, so a notebook
  has room for one beside its figures;
- the animation appears in 06 (the step), 08 (a replayed session) and 09 (the kick), as
  the player, with its one-line summary as the text form.
"""

from pathlib import Path

import nbformat
import pytest

NB_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))
MAX_NOTEBOOK_BYTES = 1_000_000
MAX_ANIMATION_BYTES = 450_000
ANIMATED = ("06", "08", "09")


def _players(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            if "_anim_img" in data.get("text/html", ""):
                yield cell, data


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_under_1_MB(path):
    size = path.stat().st_size
    assert size < MAX_NOTEBOOK_BYTES, (
        f"{path.name} is {size / 1e6:.2f} MB stored; allowed: under 1 MB. Animate fewer frames "
        "(plots.animate(..., fps=, speed=, window=)) or store fewer figures.")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_animation_outputs_are_small(path):
    for cell, data in _players(path):
        size = len(data["text/html"].encode("utf-8"))
        assert size < MAX_ANIMATION_BYTES, (
            f"{path.name}, cell {cell.get('id')}: the animation stores {size / 1e3:.0f} kB; "
            f"allowed: under {MAX_ANIMATION_BYTES / 1e3:.0f} kB")


@pytest.mark.parametrize("number", ANIMATED)
def test_the_animation_appears(number):
    paths = [p for p in NOTEBOOKS if p.name.startswith(f"{number}-")]
    if not paths:
        pytest.skip(f"notebook {number} not written yet")
    players = list(_players(paths[0]))
    assert players, f"{paths[0].name} stores no plots.animate player"
    for _, data in players:
        assert data.get("text/plain", "").startswith("BeamAnimation(")
