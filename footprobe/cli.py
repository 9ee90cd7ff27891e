"""The `footprobe` command line.

Each subcommand imports what it needs when it runs, so `footprobe info` stays quick and a
missing optional piece only affects the command that uses it.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import traceback
from collections.abc import Mapping, Sequence
from typing import NoReturn

from pydantic import ValidationError

from contract.errors import REPORTED
from contract.signals import Terminated, interrupted
from footprobe import commands
from rig.sim.gl import headless_default

# isort: off
# each module registers its command: imported in the order `footprobe --help` lists them
from footprobe.commands import (  # noqa: F401
    info, recover, export, bagimport, layout, synthetic, cluster, twin, probe, explore,
    scan, incline, campaign, demo, dem, label, predict, replay, check, calibrate,
)
# isort: on


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors in footprobe's one line (argparse prints the usage first)."""

    commands: Mapping[str, argparse.ArgumentParser]  # each subcommand's parser, for its own error lines

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}; see `{self.prog} --help`\n")


def _build_parser() -> _Parser:
    parser = _Parser(prog="footprobe", description="Haptic foothold probing toolkit.",
                     epilog="Outputs: no command replaces an existing file without --force, or ever writes over one "
                            "of its inputs; every output is written to a temporary file and renamed into place "
                            "once complete. A session's log is NAME.partial until it is closed.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging; with an error, its traceback too")
    parser.add_argument("--traceback", action="store_true", help="print the full traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    for name, help_text, arguments, handler in commands.COMMANDS:
        p = sub.add_parser(name, help=help_text)
        arguments(p)
        p.set_defaults(handler=handler)
    parser.commands = sub.choices
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    headless_default()  # before anything imports MuJoCo
    parser = _build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # argparse leaves these to the top-level parser; the command's own help is the one to point to
        parser.commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    args.traceback = args.traceback or args.verbose
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    for noisy in ("matplotlib", "OpenGL"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    # started in the background (`&`, nohup), a process inherits SIGINT ignored: footprobe still stops cleanly
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, interrupted)
    try:
        return args.handler(args)
    except ValidationError as exc:
        from contract.configfile import describe

        if args.traceback:
            traceback.print_exc()
        print(f"footprobe {args.command}: error: {describe(exc)}", file=sys.stderr)
        return 2
    except (*REPORTED, ValueError, OSError, TimeoutError) as exc:
        if args.traceback:
            traceback.print_exc()
        message = " ".join(str(exc).split())  # one line, whatever a library put in its message
        print(f"footprobe {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        sigterm = isinstance(exc, Terminated)
        print(f"footprobe {args.command}: interrupted" + (" (SIGTERM)" if sigterm else ""), file=sys.stderr)
        return 128 + (signal.SIGTERM if sigterm else signal.SIGINT)


if __name__ == "__main__":
    sys.exit(main())
