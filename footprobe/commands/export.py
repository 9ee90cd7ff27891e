"""`footprobe export`: a footprobe log as a ROS 2 bag (standard messages, the leg's URDF, footprobe_msgs)."""

from __future__ import annotations

import argparse
import json

from footprobe.commands import command
from footprobe.options import add_force, add_json


def _export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="a footprobe log")
    p.add_argument("-o", "--output", required=True, help="the bag: a folder (metadata.yaml and an MCAP file)")
    p.add_argument("--format", choices=("ros2",), default="ros2", help="ros2: a rosbag2 bag, MCAP storage, CDR")
    add_force(p)
    add_json(p)


@command("export", "a footprobe log as a ROS 2 bag (standard messages, the leg's URDF, footprobe_msgs)",
         _export_arguments)
def _cmd_export(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from ros.export import export_ros2, format_export

    report = export_ros2(args.log, args.output, force=args.force)
    print(json.dumps(asdict(report), indent=2) if args.json else format_export(report))
    return 0
