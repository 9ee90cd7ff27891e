"""`footprobe demo`: the end-to-end demo on the virtual rig (what `make demo` runs)."""

from __future__ import annotations

import argparse

from footprobe.commands import command
from footprobe.options import number


def _demo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="logs/demo", help="report folder")
    p.add_argument("--footholds", default="grid:10x10", help="the blocks session's footholds (grid:6x6 is quicker)")
    p.add_argument("--incline-cycles", type=number(int, 1), default=2)
    p.add_argument("--force", action="store_true", help="replace an earlier demo's report in --out")


@command("demo", "the end-to-end demo on the virtual rig (what `make demo` runs)", _demo_arguments)
def _cmd_demo(args: argparse.Namespace) -> int:
    from footprobe.demo import run_demo

    return run_demo(args.out, footholds=args.footholds, incline_cycles=args.incline_cycles, force=args.force)
