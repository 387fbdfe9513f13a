"""Command-line entry point: argument parsing, logging set-up, errors -> one line + exit code.

No science here: each sub-command lives in ``shellinfer.commands.<name>``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from . import __version__
from .commands import COMMANDS
from .errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, ShellInferError, sigterm_as_interrupt


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments as one ``shellinfer: ...`` line with exit status 2 (EXIT_BAD_INPUT)."""

    def error(self, message):  # noqa: D401 - argparse API
        sys.stderr.write(f"shellinfer: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="shellinfer", description="Infer what a deflated elastic capsule is made of: thickness, Poisson ratio, Young modulus.")
    parser.add_argument("--version", action="version", version=f"shellinfer {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"shellinfer.commands.{name}")
        except ModuleNotFoundError as exc:  # a command not built yet must not break the others
            if exc.name == f"shellinfer.commands.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    sigterm_as_interrupt()
    try:
        return int(args.func(args) or 0)
    except ShellInferError as exc:
        sys.stderr.write(f"shellinfer: {exc}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("shellinfer: interrupted\n")
        return EXIT_INTERRUPTED
    except Exception as exc:
        # An interrupt raised inside a callback from compiled code (numba, a sparse solver)
        # arrives wrapped, e.g. as SystemError with the KeyboardInterrupt as its context.
        if _caused_by_interrupt(exc):
            sys.stderr.write("shellinfer: interrupted\n")
            return EXIT_INTERRUPTED
        raise


def _caused_by_interrupt(exc: BaseException) -> bool:
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
