"""`footprobe probe`: a probe session: scan, then probe every foothold."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from footprobe.commands import command
from footprobe.options import (
    add_force,
    add_json,
    add_live_options,
    add_max_hours,
    add_terrain,
    add_virtual_rig_options,
    live_config,
    named_inputs,
    number,
    protocol_of,
    rig_config,
)


def _probe_arguments(p: argparse.ArgumentParser) -> None:
    add_virtual_rig_options(p)
    add_live_options(p)
    add_terrain(p)
    p.add_argument("--footholds", default="grid:3x3", help="grid:NxM or FILE.csv (x, y in m, terrain frame)")
    p.add_argument("--protocol", help="PROTOCOL.toml with ProbeProtocol fields")
    p.add_argument("--scan-frames", type=number(int, 0, 10_000), default=10, help="depth frames first (0: no scan)")
    p.add_argument("--realtime", action="store_true",
                   help="paced to the wall clock: sim runs no faster than real time; twin connects to a "
                        "`footprobe twin` process; hardware is always real time")
    p.add_argument("-o", "--output", default="logs/probe.mcap")
    add_force(p)
    add_max_hours(p)
    add_json(p)


@command("probe", "a probe session: scan, then probe every foothold", _probe_arguments)
def _cmd_probe(args: argparse.Namespace) -> int:
    from rig.experiment import format_summary, parse_footholds, probe_session

    cfg = rig_config(args)
    result, _ = probe_session(cfg, parse_footholds(args.footholds), Path(args.output), protocol_of(args),
                              scan_frames=args.scan_frames, realtime=args.realtime, progress=not args.json,
                              live=live_config(args), force=args.force, max_hours=args.max_hours,
                              inputs=named_inputs(args))
    print(json.dumps(result, indent=2) if args.json else format_summary(result))
    return 0
