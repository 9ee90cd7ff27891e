"""`footprobe twin`: run the virtual rig in real time as its own process, serving every device."""

from __future__ import annotations

import argparse

from footprobe.commands import command
from footprobe.options import POSITIVE, add_terrain, add_virtual_rig_options, rig_config


def _twin_arguments(p: argparse.ArgumentParser) -> None:
    add_virtual_rig_options(p)
    add_terrain(p)
    p.add_argument("--duration", type=POSITIVE, help="stop after this many seconds (default: until Ctrl-C)")


@command("twin", "run the virtual rig in real time as its own process, serving every device", _twin_arguments)
def _cmd_twin(args: argparse.Namespace) -> int:
    from rig.twin import serve

    serve(rig_config(args), args.duration)
    return 0
