"""footprobe's rig side: devices, simulation, twin, recorder, log format, CLI."""

import os
import sys

# MuJoCo picks its GL backend when it is first imported; its default (GLFW) needs a display. Headless Linux
# machines (CI, a rig's PC over ssh) render offscreen through EGL instead. An explicit MUJOCO_GL wins.
if sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ \
        and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ["MUJOCO_GL"] = "egl"
