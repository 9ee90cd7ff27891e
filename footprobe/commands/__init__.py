"""The subcommands, one module each: `command` registers a handler with its options (`footprobe.cli` imports
the modules in the order `footprobe --help` lists them).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

Handler = Callable[[argparse.Namespace], int]
Arguments = Callable[[argparse.ArgumentParser], None]
COMMANDS: list[tuple[str, str, Arguments, Handler]] = []


def command(name: str, help_text: str, arguments: Arguments) -> Callable[[Handler], Handler]:
    """Register a subcommand: its options (`arguments`) are defined beside its handler."""
    def register(handler: Handler) -> Handler:
        COMMANDS.append((name, help_text, arguments, handler))
        return handler

    return register
