"""`footprobe check`: bring-up check of a real rig: identify, configure (never enable) and stream every device."""

from __future__ import annotations

import argparse
import sys

from footprobe.commands import command
from footprobe.options import POSITIVE


def _check_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", required=True, help="a hardware-mode RIG.toml")
    p.add_argument("--duration", type=POSITIVE, default=2.0, help="seconds of streaming per device (default 2)")


@command("check", "bring-up check of a real rig: identify, configure (never enable) and stream every device",
         _check_arguments)
def _cmd_check(args: argparse.Namespace) -> int:
    from rig.bringup import check_rig, format_table
    from rig.config import RigConfig

    rows = check_rig(RigConfig.load(args.rig), args.duration)
    print(format_table(rows), flush=True)
    failed = [r.device for r in rows if not r.passed]
    if failed:
        print(f"check: {len(failed)} of {len(rows)} failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    print(f"check: all {len(rows)} passed")
    return 0
