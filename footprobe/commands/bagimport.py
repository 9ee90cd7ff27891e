"""`footprobe import`: a ROS 2 or ROS 1 bag as a footprobe log, by a MAP.toml."""

from __future__ import annotations

import argparse
import json
import sys

from footprobe.commands import command
from footprobe.options import add_force, add_json


def _import_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="a rosbag2 folder, a .mcap or .db3 file, or a ROS 1 .bag")
    p.add_argument("-o", "--output", required=True, help="the footprobe log to write")
    p.add_argument("--map", help="MAP.toml: which topic is what, joint names, frames, rig (README, 'ROS 2 bags'); "
                                 "not needed for a bag footprobe exported")
    add_force(p)
    add_json(p)


@command("import", "a ROS 2 or ROS 1 bag as a footprobe log, by a MAP.toml", _import_arguments)
def _cmd_import(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from ros.bagimport import format_import, import_bag
    from ros.bagmap import load_map

    bag_map = load_map(args.map) if args.map else None
    report = import_bag(args.bag, args.output, bag_map, args.map, force=args.force,
                        command=" ".join(["footprobe", *sys.argv[1:]]))
    for warning in report.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(json.dumps(asdict(report), indent=2) if args.json else format_import(report))
    return 0
