"""The `wheelinsd` command: discovers subcommands in `wheelinsd.commands` and runs one."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from wheelinsd import __version__, commands
from wheelinsd.errors import UserError


class Parser(argparse.ArgumentParser):
    """A usage error is one line (as a `UserError` is) with exit status 2: a wrong option is
    named, not buried under a usage block that for some commands spans ten lines."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # `--origin -33.9,151.2,40`: a comma-separated list of numbers that starts with a minus
        # is a value, as a lone negative number already is (argparse's own rule, widened)
        self._negative_number_matcher = re.compile(
            r"^-\d+$|^-\d*\.\d+$|^-\d*\.?\d+(,-?\d*\.?\d+)+$")

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE (see PROG --help)`` and exit 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """Build the parser with one subparser per module in `wheelinsd.commands` (modules whose
    name starts with ``_`` are helpers the commands share)."""
    parser = Parser(
        prog="wheelinsd",
        description="Dead reckoning from a wheel-mounted MEMS IMU: daemon, replay and tools.",
    )
    parser.add_argument("--version", action="version", version=f"wheelinsd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):  # a helper of the commands, not one
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    return parser


def _innermost(parser: argparse.ArgumentParser, args: argparse.Namespace
               ) -> argparse.ArgumentParser:
    """The parser of the deepest subcommand ``args`` chose (``wheelinsd calibrate radius``)."""
    while True:
        chosen = next((a.choices[getattr(args, a.dest)] for a in parser._actions
                       if isinstance(a, argparse._SubParsersAction)
                       and getattr(args, a.dest, None) in a.choices), None)
        if chosen is None:
            return parser
        parser = chosen


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for a user error, stated in one line)."""
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # named by the (sub)command they were given to, with its --help
            _innermost(parser, args).error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help, --version, --list (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"wheelinsd {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
