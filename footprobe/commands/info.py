"""`footprobe info`: topics, rates, duration and embedded config of a log."""

from __future__ import annotations

import argparse
import json

from footprobe.commands import command
from footprobe.options import add_json


def _info_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log")
    add_json(p)


@command("info", "topics, rates, duration and embedded config of a log", _info_arguments)
def _cmd_info(args: argparse.Namespace) -> int:
    from analysis.info import format_info, log_info

    info = log_info(args.log)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0
