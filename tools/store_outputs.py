#!/usr/bin/env python3
# tools/store_outputs.py - re-execute notebooks in place so their stored outputs are current
"""Re-execute notebooks and store their outputs (what nbval compares against).

    python tools/store_outputs.py notebooks/06-step-simulation.ipynb [...]

Runs with the inline matplotlib backend, as JupyterLab does (do not set MPLBACKEND), in the
notebook's folder, with the current interpreter's kernel. Then check with
``pytest --nbval --nbval-current-env notebooks``.
"""

import os
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient


def store(path):
    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    os.environ.pop("MPLBACKEND", None)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    for cell in nb.cells:   # keep diffs small: no per-run execution timestamps
        cell.metadata.pop("execution", None)
    nbformat.write(nb, path)
    print(f"stored {path.name}")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        print(__doc__)
        sys.exit(2)
    for p in sys.argv[1:]:
        store(p)
