"""MuJoCo's GL backend on machines without a display."""

from __future__ import annotations

import os
import sys


def headless_default() -> None:
    """Choose EGL (offscreen, Mesa on the CPU) when MUJOCO_GL is unset and there is no display.

    MuJoCo reads MUJOCO_GL once, when it is first imported, and its default (GLFW) needs a display; so this
    runs in a process's entry point, before anything imports MuJoCo. An explicit MUJOCO_GL wins."""
    if sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ \
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ["MUJOCO_GL"] = "egl"
