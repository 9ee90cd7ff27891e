"""`footprobe recover`: save what is readable from a truncated log into an indexed copy."""

from __future__ import annotations

import argparse
import json

from footprobe.commands import command
from footprobe.options import add_force, add_json


def _recover_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log")
    p.add_argument("-o", "--output", required=True)
    add_force(p)
    add_json(p)


@command("recover", "save what is readable from a truncated log into an indexed copy", _recover_arguments)
def _cmd_recover(args: argparse.Namespace) -> int:
    from logformat.recover import recover

    report = recover(args.log, args.output, force=args.force)
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
        return 0
    span = (report.last_log_time_ns - report.first_log_time_ns) * 1e-9
    print(f"recovered {report.messages} messages ({span:.3f} s) in {report.chunks} chunks, "
          f"{report.metadata} metadata, {report.attachments} attachments -> {report.output}")
    print(f"dropped the last {report.dropped_bytes} of {report.file_size} bytes "
          f"({report.bad_chunks} unreadable chunks; stopped at: {report.stop_reason})")
    return 0
