# cli - the `bblab` command: a thin face over the library
"""The ``bblab`` command line.

Each command group is a module ``bblab.cli.<group>`` defining ``register(subparsers)``;
its sub-commands set ``func=run`` where ``run(args) -> int`` is the exit code. Only the
module of the command given is imported (:data:`COMMANDS`): ``bblab model --json`` loads the
model, not the grader's nbval and nbformat; ``bblab``, ``bblab --help`` and an unknown
command load them all, to list every command.

Bad input exits with code 2 and one line in argparse's style,
``bblab <cmd>: error: <field>: <value> <why>; allowed: <range>``, and never a traceback:

* :func:`number` is the ``type=`` of every numeric option: it refuses text that is not a
  number, NaN, infinity and values outside the option's stated range (argparse then prints
  ``argument --step: ...``); :func:`add_number` also puts the range in the option's help;
* a check that needs more than one option raises :func:`bad_value` (a :class:`UsageError`);
* a ValueError from the library's own validation (which names the field, value and range)
  is printed the same way.

:func:`json_text` prints strict JSON (no ``NaN`` or ``Infinity``) and :func:`warning`
prints a ``WARNING: ...`` line on stderr.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import re
import sys

__all__ = [
    "COMMANDS",
    "COMMAND_MODULES",
    "UsageError",
    "add_number",
    "bad_value",
    "build_parser",
    "json_text",
    "main",
    "number",
    "warning",
]

#: Command-group modules, in help order.  A module that is not there yet is skipped.
COMMAND_MODULES = ("model", "diagnose", "design", "simulate", "rig", "grade")

#: Each command and the module that registers it (``tests/test_cli_lazy.py`` checks this
#: against what the modules register).
COMMANDS = {"model": "model", "diagnose": "diagnose", "design": "design",
            "simulate": "simulate", "rig": "rig", "grade": "grade", "student-version": "grade"}


class UsageError(ValueError):
    """Bad command-line input: :func:`main` prints ``bblab <cmd>: error: <message>``, exit 2."""


def bad_value(field, value, why, allowed):
    """The :class:`UsageError` for one bad value, worded ``<field>: <value> <why>; allowed: ...``.

    Examples
    --------
    >>> str(bad_value("--rate", "0", "is out of range", "0.1 <= HZ <= 1e+05"))
    '--rate: 0 is out of range; allowed: 0.1 <= HZ <= 1e+05'
    """
    return UsageError(f"{field}: {value} {why}; allowed: {allowed}")


def _range_text(low, high, low_open, high_open, integer, unit, nonzero=False):
    kind = "an integer" if integer else "a finite number"
    if nonzero:
        kind += " other than 0"
    if low is not None and high is not None:
        text = f"{low:g} {'<' if low_open else '<='} x {'<' if high_open else '<='} {high:g}"
    elif low is not None:
        text = f"x {'>' if low_open else '>='} {low:g}"
    elif high is not None:
        text = f"x {'<' if high_open else '<='} {high:g}"
    else:
        text = ""
    text = f"{kind}, {text}" if text else kind
    return text + (f" ({unit})" if unit else "")


def number(low=None, high=None, *, low_open=False, high_open=False, integer=False, nonzero=False,
           unit=""):
    """An argparse ``type=``: a finite number (or an integer) inside ``[low, high]``.

    Parameters
    ----------
    low, high : float, optional
        Bounds; None for none.  NaN and infinity are always refused.
    low_open, high_open : bool
        Exclude the bound itself.
    integer : bool
        Accept only integers (written without a fraction or exponent).
    nonzero : bool
        Refuse 0.
    unit : str
        Shown after the range.

    Returns
    -------
    callable
        ``parse(text) -> float or int``, raising ``argparse.ArgumentTypeError``; its
        ``allowed`` attribute is the range as text.

    Examples
    --------
    >>> rate = number(0.1, 1e5, unit="Hz")
    >>> rate("100"), rate.allowed
    (100.0, 'a finite number, 0.1 <= x <= 100000 (Hz)')
    >>> rate("nan")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: 'nan' is not finite; allowed: a finite number, 0.1 <= x <= 100000 (Hz)
    """
    allowed = _range_text(low, high, low_open, high_open, integer, unit, nonzero)

    def parse(text):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if integer else 'a number'}; allowed: {allowed}"
            ) from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not finite; allowed: {allowed}")
        if (
            (low is not None and (v <= low if low_open else v < low))
            or (high is not None and (v >= high if high_open else v > high))
            or (nonzero and v == 0)
        ):
            raise argparse.ArgumentTypeError(f"{text!r} is out of range; allowed: {allowed}")
        return v

    parse.allowed = allowed
    parse.__name__ = "integer" if integer else "number"  # argparse's fallback message uses it
    return parse


def add_number(parser, *flags, low=None, high=None, low_open=False, high_open=False,
               integer=False, nonzero=False, unit="", help="", **kwargs):
    """``parser.add_argument(*flags, type=number(...))`` with the allowed range in the help."""
    kind = number(low, high, low_open=low_open, high_open=high_open, integer=integer,
                  nonzero=nonzero, unit=unit)
    text = f"{help}; allowed: {kind.allowed}" if help else f"allowed: {kind.allowed}"
    return parser.add_argument(*flags, type=kind, help=text.replace("%", "%%"), **kwargs)


def _first_non_finite(value, path=""):
    """(path, value) of the first NaN or infinite float in a JSON-like document, or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else (path, value)
    if isinstance(value, dict):
        items = ((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
    elif isinstance(value, (list, tuple)):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for sub, v in items:
        hit = _first_non_finite(v, sub)
        if hit:
            return hit
    return None


def json_text(doc, *, why="is not finite", allowed="finite numbers"):
    """``doc`` as strict JSON text (``allow_nan=False``), indented.

    Raises
    ------
    ValueError
        Naming the first entry that is NaN or infinite (JSON has neither).

    Examples
    --------
    >>> json_text({"A": [[0.0, 1.0]]})
    '{\\n  "A": [\\n    [\\n      0.0,\\n      1.0\\n    ]\\n  ]\\n}'
    >>> json_text({"A": [[0.0, float("inf")]]})
    Traceback (most recent call last):
    ...
    ValueError: A[0][1] = inf is not finite; allowed: finite numbers
    """
    hit = _first_non_finite(doc)
    if hit:
        raise ValueError(f"{hit[0]} = {hit[1]!r} {why}; allowed: {allowed}")
    return json.dumps(doc, indent=2, allow_nan=False)


def warning(text):
    """Print ``WARNING: <text>`` on stderr."""
    print(f"WARNING: {text}", file=sys.stderr)


def _command(argv):
    """The command named in ``argv`` (its first word), or None (none, an option, unknown)."""
    if argv and not argv[0].startswith("-") and argv[0] in COMMANDS:
        return argv[0]
    return None


def build_parser(argv=None):
    """Build the argument parser: with only the group of the command in ``argv``, if any,
    else with every available command group (for the help and argparse's errors)."""
    parser = argparse.ArgumentParser(prog="bblab", description="bblab: the ball-and-beam control lab")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    command = _command(list(argv or []))
    groups = COMMAND_MODULES if command is None else (COMMANDS[command],)
    for name in groups:
        try:
            mod = importlib.import_module(f"bblab.cli.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"bblab.cli.{name}":
                continue
            raise
        mod.register(sub)
    return parser


_NEGATIVE = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


def _join_negative_values(argv):
    """``--poles -6+6j,-6-6j`` as ``--poles=-6+6j,-6-6j``: argparse takes a value that starts
    with ``-`` for an option unless it is a plain negative number (``-1e-3``, ``-6,-20`` and
    ``-6+6j`` are not), and would say "expected one argument".

    Examples
    --------
    >>> _join_negative_values(["design", "--poles", "-6+6j,-6-6j,-20,-60", "--step", "-1e-3"])
    ['design', '--poles=-6+6j,-6-6j,-20,-60', '--step=-1e-3']
    """
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if (a.startswith("--") and "=" not in a and len(a) > 2 and i + 1 < len(argv)
                and _NEGATIVE.match(argv[i + 1])):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
        else:
            out.append(a)
            i += 1
    return out


def main(argv=None):
    """Run the CLI; returns the exit code (2 for bad input, with a message on stderr)."""
    argv = _join_negative_values(sys.argv[1:] if argv is None else list(argv))
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: --help (0) or a usage error (2, message printed)
        return e.code if isinstance(e.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ValueError as e:
        print(f"bblab {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `bblab model --json | head`: the reader left; no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
