# cli - the `bblab` command: a thin face over the library
"""The ``bblab`` command line.

Each command group is a module ``bblab.cli.<group>`` defining ``register(subparsers)``;
its sub-commands set ``func=run`` where ``run(args) -> int`` is the exit code.
Bad input exits with code 2 and a message that names the field.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

#: Command-group modules, in help order.  A module that is not there yet is skipped.
COMMAND_MODULES = ("model", "diagnose", "design", "simulate", "rig", "grade")


def build_parser():
    """Build the argument parser with every available command group."""
    parser = argparse.ArgumentParser(prog="bblab", description="bblab: the ball-and-beam control lab")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(f"bblab.cli.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"bblab.cli.{name}":
                continue
            raise
        mod.register(sub)
    return parser


def main(argv=None):
    """Run the CLI; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ValueError as e:
        print(f"bblab {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
