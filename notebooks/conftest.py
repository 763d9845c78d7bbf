# conftest.py - nbval on notebooks/: compare animation players without their PNG frames
"""Give nbval ``nbval-sanitize.cfg`` (beside this file) when no sanitize file was named.

``python -m pytest --nbval notebooks/...`` then compares a ``bblab.plots.animate`` player
without the bytes of its embedded frames, as nbval compares no ``image/png`` output. A
``--nbval-sanitize-with FILE`` on the command line replaces it (nbval takes one file).
"""

from pathlib import Path

SANITIZE = Path(__file__).resolve().with_name("nbval-sanitize.cfg")


def pytest_configure(config):
    opt = config.option
    if hasattr(opt, "nbval_sanitize_with") and not (opt.nbval_sanitize_with
                                                    or getattr(opt, "sanitize_with", None)):
        opt.nbval_sanitize_with = str(SANITIZE)
