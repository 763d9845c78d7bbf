"""The bblab command imports only the module of the command it runs (issue 12, item 3)."""

import subprocess
import sys
from pathlib import Path

import pytest

from bblab import cli

ROOT = Path(__file__).resolve().parent.parent


def _registered(group):
    import argparse
    import importlib

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    importlib.import_module(f"bblab.cli.{group}").register(sub)
    return set(sub.choices)


def test_every_command_is_mapped_to_the_module_that_registers_it():
    seen = {}
    for group in cli.COMMAND_MODULES:
        for command in _registered(group):
            seen[command] = group
    assert seen == cli.COMMANDS


def _modules_after(argv):
    code = ("import sys; from bblab.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "print(' '.join(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return set(out.stdout.split())


def test_bblab_model_loads_neither_the_grader_nor_the_rig_nor_sympy():
    mods = _modules_after(["model", "--json"])
    assert "bblab.cli.model" in mods and "bblab.model.models" in mods
    for heavy in ("bblab.cli.grade", "bblab.grading", "nbval", "nbformat", "jsonschema",
                  "bblab.cli.rig", "bblab.rig", "bblab.cli.simulate", "bblab.simulate",
                  "sympy", "numba", "control", "scipy.signal", "matplotlib"):
        assert heavy not in mods, heavy   # the JSON needs numpy only (model.matrices)


@pytest.mark.parametrize("argv", [[], ["--help"], ["nonsense"]])
def test_help_and_errors_still_list_every_command(argv, capsys):
    code = cli.main(argv)
    assert code in (0, 2)
    text = capsys.readouterr()
    listing = text.out + text.err
    for command in ("model", "design", "simulate", "rig", "grade", "student-version"):
        assert command in listing
