"""`footprobe layout`: a Foxglove layout for footprobe logs or exported bags: leg, forces, depth, events."""

from __future__ import annotations

import argparse

from footprobe.commands import command
from footprobe.options import add_force


def _layout_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--for", dest="kind", choices=("log", "ros2"), default="log",
                   help="log: footprobe's own logs; ros2: the bags `footprobe export` writes")
    p.add_argument("-o", "--output", required=True, help="the layout's JSON file (Foxglove: Layouts > Import)")
    add_force(p)


@command("layout", "a Foxglove layout for footprobe logs or exported bags: leg, forces, depth, events",
         _layout_arguments)
def _cmd_layout(args: argparse.Namespace) -> int:
    from contract.output import write_text
    from ros.layouts import layout_json

    path = write_text(args.output, layout_json(args.kind), force=args.force)
    print(f"-> {path}")
    return 0
