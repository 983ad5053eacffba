"""The ``elastocal`` command: one subcommand per job, each with ``--help``.

The libraries contribute the subcommands that need only themselves (and calib) from a
``commands`` module with a ``register(subparsers)`` function; the commands that chain
packages live here, in the app package. Command functions only parse arguments and call
the public API. User errors (:class:`calib.utils.errors.ElastocalError`) print one line and exit
2; so does a missing optional dependency (:mod:`calib.utils.extras`); anything else is a bug and
prints one line plus a hint (``--debug`` shows the traceback). Ctrl-C prints one line and
exits 130, SIGTERM one line and exit 143 (128 + the signal number, as a shell reports it);
both unwind the command like an error, so its temporary files go and its worker processes
(:mod:`calib.utils.workers`) are stopped.

Environment errors (``OSError``: no permission, a full disk, a read-only file system, a
file where a folder is expected) are not bugs either: one line naming the path, exit 2.
Argument errors are one line too (``prog: error: argument --x: ...``), without the usage
block that argparse prints by default.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from calib.utils.errors import ElastocalError, describe_os_error
from calib.utils.extras import as_missing_extra
from calib.utils.workers import Terminated, sigterm_raises

#: modules that register subcommands, in the order they appear in --help
COMMAND_MODULES = (
    "elastocal.commands.calibrate",
    "elastocal.commands.paper_sim",
    "elastocal.commands.design",
    "elastocal.commands.synth",
    "elastocal.commands.vision",
    "elastocal.commands.handeye",
    "elastocal.commands.lab",
    "elastocal.commands.points",
    "elastocal.commands.run",
)


class UsageError(Exception):
    """A bad command line; ``str()`` is the one line to print (exit status 2)."""


class OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, without the usage block (:func:`main`
    prints it and returns 2)."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: error: {message} (see '{self.prog} --help')")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="elastocal",
        description="Calibrate serial robot arms with highly elastic joints from camera images.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars or info")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND",
                                parser_class=OneLineErrorParser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as e:
        print(e, file=sys.stderr)
        return 2
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(message)s",
        stream=sys.stderr,
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        with sigterm_raises():
            rc = args.func(args)
        return 0 if rc is None else int(rc)
    except ElastocalError as e:
        print(f"elastocal {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print(f"elastocal {args.command}: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print(f"elastocal {args.command}: terminated", file=sys.stderr)
        return 143
    except OSError as e:
        if args.debug:
            raise
        print(f"elastocal {args.command}: error: {describe_os_error(e)}", file=sys.stderr)
        return 2
    except Exception as e:
        missing = as_missing_extra(e)
        if missing is not None and not args.debug:
            print(f"elastocal {args.command}: error: {missing}", file=sys.stderr)
            return missing.exit_code
        if args.debug:
            raise
        print(
            f"elastocal {args.command}: internal error: {type(e).__name__}: {e} "
            "(run with --debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 3


if __name__ == "__main__":
    sys.exit(main())
