"""`footprobe scan`: record a depth scan of the terrain."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from footprobe.commands import command
from footprobe.options import (
    add_force,
    add_json,
    add_live_options,
    add_terrain,
    add_virtual_rig_options,
    live_config,
    named_inputs,
    number,
    rig_config,
)


def _scan_arguments(p: argparse.ArgumentParser) -> None:
    add_virtual_rig_options(p)
    add_live_options(p)
    add_terrain(p)
    p.add_argument("--frames", type=number(int, 1, 10_000), default=30)
    p.add_argument("-o", "--output", default="logs/scan.mcap")
    add_force(p)
    add_json(p)


@command("scan", "record a depth scan of the terrain", _scan_arguments)
def _cmd_scan(args: argparse.Namespace) -> int:
    from rig.experiment import scan_session

    result = scan_session(rig_config(args), Path(args.output), args.frames, live=live_config(args), force=args.force,
                          inputs=named_inputs(args))
    print(json.dumps(result, indent=2) if args.json else
          f"{result['frames']} depth frames ({100 * result['valid_fraction']:.1f}% of pixels see terrain) -> "
          f"{result['log']}")
    return 0
