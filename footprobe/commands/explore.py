"""`footprobe explore`: active exploration: choose each foothold to probe from the DEM and the labels so far."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from analysis.choices import EXPLORE_MODEL, EXPLORE_MODELS, STRATEGIES
from footprobe.commands import command
from footprobe.options import (
    POSITIVE,
    add_force,
    add_json,
    add_max_hours,
    add_terrain,
    add_virtual_rig_options,
    named_inputs,
    number,
    protocol_of,
    rig_config,
)


def _explore_arguments(p: argparse.ArgumentParser) -> None:
    add_virtual_rig_options(p)
    add_terrain(p)
    p.add_argument("--budget", type=number(int, 1, 10_000), default=50, help="probes at most (default 50)")
    p.add_argument("--strategy", choices=STRATEGIES, default="spread",
                   help="how the next foothold is chosen (analysis.exploration; default spread)")
    p.add_argument("--model", choices=EXPLORE_MODELS, default=EXPLORE_MODEL,
                   help=f"the predictor refitted after each probe (default {EXPLORE_MODEL}: the physics or the forward "
                        "model, whichever cross-validates better on the labels so far)")
    p.add_argument("--stop", choices=("budget", "map_change"), default="budget",
                   help="map_change: stop before the budget once the predicted map moves less than --stop-tolerance "
                        "(mean |change| of mu_F) in each of --stop-window refits in a row, with at least 10 labels")
    p.add_argument("--stop-tolerance", type=POSITIVE, default=0.002)
    p.add_argument("--stop-window", type=number(int, 1, 1000), default=5)
    p.add_argument("--spacing", type=number(float, 1, 50), default=5.0, help="candidate lattice spacing, mm")
    p.add_argument("--holdout", type=number(int, 0, 30), default=0,
                   help="probe an N x N grid of held-out footholds first: the curve's MAE on measured labels too "
                        "(with --compare, probed once and shared)")
    p.add_argument("--dem", help="a DEM.npz (footprobe dem) instead of scanning: a rig without a depth camera")
    p.add_argument("--scan-frames", type=number(int, 1, 10_000), default=10, help="depth frames of the scan")
    p.add_argument("--protocol", help="PROTOCOL.toml with ProbeProtocol fields")
    p.add_argument("--realtime", action="store_true", help="paced to the wall clock (as probe --realtime)")
    p.add_argument("--compare", action="store_true",
                   help="run every strategy (or --strategies) on the same terrain and seed, the grid with "
                        "--grid-budget probes: one log each (NAME-<strategy>.mcap) and the learning curves (NAME.png)")
    p.add_argument("--strategies", help="with --compare: a comma list (default: all)")
    p.add_argument("--grid-budget", type=number(int, 1, 10_000), default=100, help="with --compare: the grid's probes")
    p.add_argument("-o", "--output", default="logs/explore.mcap")
    add_force(p)
    add_max_hours(p)
    add_json(p)


@command("explore", "active exploration: choose each foothold to probe from the DEM and the labels so far",
         _explore_arguments)
def _cmd_explore(args: argparse.Namespace) -> int:
    from analysis.candidates import ExploreParams
    from analysis.dem import Dem
    from footprobe.explore import compare, explore_session, format_compare, format_explore

    cfg = rig_config(args)
    params = ExploreParams(budget=args.budget, strategy=args.strategy, model=args.model, seed=args.seed or 0,
                           spacing_m=args.spacing * 1e-3, stop=args.stop, stop_tolerance=args.stop_tolerance,
                           stop_window=args.stop_window, holdout=args.holdout)
    protocol = protocol_of(args)
    dem = Dem.load(args.dem) if args.dem else None
    inputs = named_inputs(args)
    opts = {"protocol": protocol, "dem": dem, "scan_frames": args.scan_frames, "progress": not args.json,
            "force": args.force, "max_hours": args.max_hours, "inputs": inputs}
    if args.compare:
        names = [s.strip() for s in args.strategies.split(",") if s.strip()] if args.strategies else None
        result = compare(cfg, params, Path(args.output), names, args.grid_budget, **opts)
        print(json.dumps(result, indent=2) if args.json else format_compare(result))
        return 0
    if args.strategies:
        raise ValueError("--strategies goes with --compare")
    result = explore_session(cfg, params, Path(args.output), realtime=args.realtime, **opts).as_dict()
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "curve_detail"}, indent=2))
    else:
        print(format_explore(result))
    return 0
