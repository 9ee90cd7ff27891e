"""Ctrl-C and SIGTERM: how a footprobe process stops. Either unwinds the main thread through every context
manager, so logs close and drives disable, as a fault does.

- The command line (`footprobe ...`) takes both as an interrupt (`interrupted`): the first unwinds, the ones after it
  are ignored, and the exit code says which signal it was (130, 143).
- A program of one's own that opens a `logformat.writer.Recorder` gets SIGTERM as SystemExit(143) while the log is
  open (`SigtermExit`), unless something else (such as the command line) handles SIGTERM already.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: it unwinds through every context manager (logs close, drives disable)."""


def interrupted(signum: int, frame: FrameType | None) -> None:
    """The first Ctrl-C or SIGTERM unwinds the command (logs close, drives disable); the ones after it are
    ignored, so that pressing Ctrl-C again cannot cut that short, nor break MuJoCo's exit handlers."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    raise Terminated(signum) if signum == signal.SIGTERM else KeyboardInterrupt


class SigtermExit:
    """SIGTERM raises SystemExit(128 + 15) in the main thread while installed: `install()`, then `restore()`."""

    def __init__(self, previous: object) -> None:
        self.previous = previous

    @classmethod
    def install(cls) -> SigtermExit | None:
        """Installed in the main thread when SIGTERM has its default action; None otherwise (somebody handles it)."""
        if threading.current_thread() is not threading.main_thread():
            return None
        if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
            return None
        return cls(signal.signal(signal.SIGTERM, _raise_system_exit))

    def restore(self) -> None:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self.previous)  # type: ignore[arg-type]  # what signal.signal returned


def _raise_system_exit(signum: int, frame: FrameType | None) -> None:
    # Unwinds the main thread through every `with Recorder(...)`, which closes the log cleanly.
    raise SystemExit(128 + signum)
