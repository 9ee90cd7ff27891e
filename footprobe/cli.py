"""The `footprobe` command line.

Each subcommand imports what it needs when it runs, so `footprobe info` stays quick and a
missing optional piece only affects the command that uses it.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from pydantic import ValidationError

from contract.errors import REPORTED
from contract.signals import Terminated, interrupted
from rig.sim.gl import headless_default

if TYPE_CHECKING:
    from contract.probemaths import ProbeProtocol
    from rig.config import RigConfig
    from rig.live import LiveConfig

Handler = Callable[[argparse.Namespace], int]
Arguments = Callable[[argparse.ArgumentParser], None]
_COMMANDS: list[tuple[str, str, Arguments, Handler]] = []


def command(name: str, help_text: str, arguments: Arguments) -> Callable[[Handler], Handler]:
    """Register a subcommand: its options (`arguments`) are defined beside its handler."""
    def register(handler: Handler) -> Handler:
        _COMMANDS.append((name, help_text, arguments, handler))
        return handler

    return register


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors in footprobe's one line (argparse prints the usage first)."""

    commands: Mapping[str, argparse.ArgumentParser]  # each subcommand's parser, for its own error lines

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}; see `{self.prog} --help`\n")


def _number(kind: type, low: float | None = None, high: float | None = None, low_open: bool = False) -> Callable:
    """An argparse type for a finite number in [low, high] (or (low, high]); inf and nan are refused."""
    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a{'n integer' if kind is int else ' number'}") \
                from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text} is not a finite number")
        if low is not None and (value <= low if low_open else value < low):
            raise argparse.ArgumentTypeError(f"{text} must be {'>' if low_open else '>='} {low:g}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{text} must be <= {high:g}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


_POSITIVE = _number(float, 0, low_open=True)
_PORT = _number(int, 1, 65535)


def _info_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log")
    _add_json(p)


@command("info", "topics, rates, duration and embedded config of a log", _info_arguments)
def _cmd_info(args: argparse.Namespace) -> int:
    from analysis.info import format_info, log_info

    info = log_info(args.log)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def _recover_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log")
    p.add_argument("-o", "--output", required=True)
    _add_force(p)
    _add_json(p)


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


def _export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="a footprobe log")
    p.add_argument("-o", "--output", required=True, help="the bag: a folder (metadata.yaml and an MCAP file)")
    p.add_argument("--format", choices=("ros2",), default="ros2", help="ros2: a rosbag2 bag, MCAP storage, CDR")
    _add_force(p)
    _add_json(p)


@command("export", "a footprobe log as a ROS 2 bag (standard messages, the leg's URDF, footprobe_msgs)",
         _export_arguments)
def _cmd_export(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from ros.export import export_ros2, format_export

    report = export_ros2(args.log, args.output, force=args.force)
    print(json.dumps(asdict(report), indent=2) if args.json else format_export(report))
    return 0


def _import_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="a rosbag2 folder, a .mcap or .db3 file, or a ROS 1 .bag")
    p.add_argument("-o", "--output", required=True, help="the footprobe log to write")
    p.add_argument("--map", help="MAP.toml: which topic is what, joint names, frames, rig (README, 'ROS 2 bags'); "
                                 "not needed for a bag footprobe exported")
    _add_force(p)
    _add_json(p)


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


def _layout_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--for", dest="kind", choices=("log", "ros2"), default="log",
                   help="log: footprobe's own logs; ros2: the bags `footprobe export` writes")
    p.add_argument("-o", "--output", required=True, help="the layout's JSON file (Foxglove: Layouts > Import)")
    _add_force(p)


@command("layout", "a Foxglove layout for footprobe logs or exported bags: leg, forces, depth, events",
         _layout_arguments)
def _cmd_layout(args: argparse.Namespace) -> int:
    from contract.output import write_text
    from ros.layouts import layout_json

    path = write_text(args.output, layout_json(args.kind), force=args.force)
    print(f"-> {path}")
    return 0


def _synthetic_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--features", choices=("F1", "F2", "F3"), default="F2")
    p.add_argument("--method", choices=("kmeans", "kmedoids", "kmedoids-paper", "fcm"),
                   help="one method only (default: kmeans for Table I and fcm for Table II)")
    p.add_argument("--k", default="3..9", help="cluster counts: 3..9, 3,5,7 or 6")
    p.add_argument("--variations", type=_number(int, 1, 1000), default=8, help="variations per shape")
    p.add_argument("--noise", type=_number(float, 0, 100), default=0.2, help="white noise, mm")
    p.add_argument("--reading", choices=("robust", "paper"), default="robust",
                   help="paper: 90° rotations and F2 of the raw heights above a base; robust: any angle, h - min "
                        "(analysis.study.Reading)")
    p.add_argument("--rotation", choices=("any", "quarter", "none"), help="override the reading's rotations")
    p.add_argument("--scale", choices=("range", "standard", "none"), default="range",
                   help="feature scaling before clustering (range: as the MATLAB toolbox)")
    p.add_argument("--seed", type=int, default=0)
    _add_json(p)
    _add_force(p)
    p.add_argument("--out", default="logs/synthetic", help="folder for the silhouette plots")


@command("synthetic", "the paper's Tables I/II and Fig. 5 on the synthetic footholds", _synthetic_arguments)
def _cmd_synthetic(args: argparse.Namespace) -> int:
    from pathlib import Path

    from analysis.study import (
        READINGS,
        parse_ks,
        shape_recovery,
        silhouette_figures,
        silhouette_paths,
        synthetic_study,
    )
    from analysis.tables import format_sweep

    methods = [args.method] if args.method else ["kmeans", "fcm"]
    reading = READINGS[args.reading]
    if args.rotation:
        reading = reading.model_copy(update={"rotation": args.rotation})
    opts = {"variations": args.variations, "noise": args.noise * 1e-3, "seed": args.seed, "reading": reading,
            "scale": args.scale}
    silhouette_paths(Path(args.out), reading, args.force)  # before any work
    sweeps = synthetic_study(args.features, methods, parse_ks(args.k), **opts)
    ari = shape_recovery(**opts)
    figures = silhouette_figures(Path(args.out), k=6, force=args.force, **opts)
    if args.json:
        print(json.dumps({"reading": reading.model_dump(), "tables": [s.as_dict() for s in sweeps],
                          "ari_k6": ari, "plots": [str(f) for f in figures]}, indent=2))
        return 0
    titles = {"kmeans": "Table I", "fcm": "Table II"}
    for sw in sweeps:
        name = titles.get(sw.method, sw.method)
        print(format_sweep(sw, f"{name}: {sw.method} on the synthetic footholds, {sw.features} ({sw.scale} scaling, "
                               f"{reading.name} reading)"))
        print()
    print("Fig. 5, adjusted Rand index of K-means k = 6 against the true shapes: "
          + ", ".join(f"{k} {v:.2f}" for k, v in ari.items()))
    print("silhouette plots (Fig. 5): " + ", ".join(str(p) for p in figures))
    return 0


def _cluster_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("table")
    p.add_argument("--method", choices=("kmeans", "kmedoids", "kmedoids-paper", "fcm"), default="kmeans")
    p.add_argument("--k", default="3..9")
    p.add_argument("--scale", choices=("range", "standard", "none"), default="range")
    p.add_argument("--seed", type=int, default=0)
    _add_json(p)


@command("cluster", "validity sweep over k on any feature table (.csv or .parquet)", _cluster_arguments)
def _cmd_cluster(args: argparse.Namespace) -> int:
    from analysis.study import paper_indices, parse_ks, read_feature_table
    from analysis.tables import format_sweep
    from analysis.validity import sweep

    X, names, dropped = read_feature_table(args.table)
    if dropped:
        print(f"footprobe cluster: {dropped} rows with missing features left out", file=sys.stderr)
    sw = sweep(X, args.method, parse_ks(args.k), paper_indices(args.method), features=args.table,
               random_state=args.seed, scale=args.scale)
    if args.json:
        print(json.dumps(sw.as_dict() | {"n": len(X), "columns": names, "rows_dropped": dropped}, indent=2))
    else:
        print(format_sweep(sw, f"{args.method} on {args.table}: {len(X)} rows x {len(names)} features"))
    return 0


def _inputs(args: argparse.Namespace) -> list[Path]:
    """Every file the command line names for a session to read (the rig TOML, the footholds CSV, the protocol,
    a terrain or DEM .npz); with RigConfig.files(), what the rig file names. No output may be one of them, with
    --force or without."""

    named = (getattr(args, name, None) for name in ("rig", "footholds", "protocol", "terrain", "dem"))
    return [Path(n) for n in named if n and Path(n).is_file()]


def _rig_config(args: argparse.Namespace) -> RigConfig:
    from rig.config import RigConfig
    from rig.session import apply_overrides

    return apply_overrides(RigConfig.load(args.rig), friction=args.friction, seed=args.seed,
                           terrain=getattr(args, "terrain", None))


def _twin_arguments(p: argparse.ArgumentParser) -> None:
    _add_virtual_rig_options(p)
    _add_terrain(p)
    p.add_argument("--duration", type=_POSITIVE, help="stop after this many seconds (default: until Ctrl-C)")


@command("twin", "run the virtual rig in real time as its own process, serving every device", _twin_arguments)
def _cmd_twin(args: argparse.Namespace) -> int:
    from rig.twin import serve

    serve(_rig_config(args), args.duration)
    return 0


def _live(args: argparse.Namespace) -> LiveConfig | None:
    if not args.live:
        return None
    from rig.live import LiveConfig

    ports = {"port": args.live_port, "grpc_port": args.live_grpc_port}
    return LiveConfig(kind=args.live, **{k: v for k, v in ports.items() if v is not None})


def _add_live_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--live", nargs="?", const="foxglove", choices=("foxglove", "rerun"),
                   help="watch the session as it runs: Foxglove's WebSocket server (ws://127.0.0.1:8765, the "
                        "default) or rerun (a viewer, or the web viewer on 127.0.0.1:9090 without a display)")
    p.add_argument("--live-port", type=_PORT, help="port of the live view (foxglove 8765, rerun web viewer 9090)")
    p.add_argument("--live-grpc-port", type=_PORT, help="rerun: the gRPC port its viewers connect to (9876)")


def _add_engine(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=_number(int, 1, 1024), help="Dask worker processes (default: one per core)")
    p.add_argument("--scheduler", help="a running Dask scheduler, tcp://HOST:8786 (default: a local cluster)")


def _print_fan_out(args: argparse.Namespace, results: list[dict], describe: Callable[[dict], str]) -> int:
    if args.json:
        print(json.dumps(results, indent=2, default=str))
        return 0
    for r in results:
        print(f"{describe(r)} -> {r['output']}")
    print(f"{len(results)} logs")
    return 0


def _add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="machine-readable output")


def _add_terrain(p: argparse.ArgumentParser) -> None:
    p.add_argument("--terrain", help="flat, incline:<deg>, blocks[:<cm>], natural or FILE.npz")


def _add_force(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true", help="replace an existing output (never an input)")


def _add_max_hours(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-hours", type=_POSITIVE, default=2.0,
                   help="refuse a session whose probes could take longer than this in rig time (default 2)")


def _add_virtual_rig_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", default="virtual",
                   help="'virtual' (in-process simulation, mode sim), 'twin' (the wire-level twin) or a RIG.toml "
                        "(its mode: hardware, twin or sim)")
    p.add_argument("--friction", type=_POSITIVE, help="override the simulated friction coefficient")
    p.add_argument("--seed", type=int, help="noise seeds, for reproducible runs")


def _protocol(args: argparse.Namespace) -> ProbeProtocol:
    import tomllib

    from rig.probe import ProbeProtocol

    if not args.protocol:
        return ProbeProtocol()
    from rig.config import describe

    try:
        with open(args.protocol) as f:
            return ProbeProtocol.model_validate(tomllib.loads(f.read()))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{args.protocol} is not valid TOML: {exc}") from None
    except ValidationError as exc:
        raise ValueError(f"{args.protocol}: {describe(exc)}") from None


def _probe_arguments(p: argparse.ArgumentParser) -> None:
    _add_virtual_rig_options(p)
    _add_live_options(p)
    _add_terrain(p)
    p.add_argument("--footholds", default="grid:3x3", help="grid:NxM or FILE.csv (x, y in m, terrain frame)")
    p.add_argument("--protocol", help="PROTOCOL.toml with ProbeProtocol fields")
    p.add_argument("--scan-frames", type=_number(int, 0, 10_000), default=10, help="depth frames first (0: no scan)")
    p.add_argument("--realtime", action="store_true",
                   help="paced to the wall clock: sim runs no faster than real time; twin connects to a "
                        "`footprobe twin` process; hardware is always real time")
    p.add_argument("-o", "--output", default="logs/probe.mcap")
    _add_force(p)
    _add_max_hours(p)
    _add_json(p)


@command("probe", "a probe session: scan, then probe every foothold", _probe_arguments)
def _cmd_probe(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rig.experiment import format_summary, parse_footholds, probe_session

    cfg = _rig_config(args)
    result, _ = probe_session(cfg, parse_footholds(args.footholds), Path(args.output), _protocol(args),
                              scan_frames=args.scan_frames, realtime=args.realtime, progress=not args.json,
                              live=_live(args), force=args.force, max_hours=args.max_hours, inputs=_inputs(args))
    print(json.dumps(result, indent=2) if args.json else format_summary(result))
    return 0


# the choices of analysis.exploration (STRATEGIES, EXPLORE_MODELS) and analysis.predictors (MODELS), spelled
# out: building the parser must not import the analysis stack, every command (the twin's real-time process
# too) builds it
_STRATEGIES = ("grid", "random", "coverage", "uncertainty", "spread")
_EXPLORE_MODELS = ("physics", "hybrid", "knn", "cluster", "forward")
_MODELS = ("cluster", "knn", "physics", "hybrid", "oracle", "forward", "forward_oracle")


def _explore_arguments(p: argparse.ArgumentParser) -> None:
    _add_virtual_rig_options(p)
    _add_terrain(p)
    p.add_argument("--budget", type=_number(int, 1, 10_000), default=50, help="probes at most (default 50)")
    p.add_argument("--strategy", choices=_STRATEGIES, default="spread",
                   help="how the next foothold is chosen (analysis.exploration; default spread)")
    p.add_argument("--model", choices=_EXPLORE_MODELS, default="physics",
                   help="the predictor refitted after each probe")
    p.add_argument("--stop", choices=("budget", "map_change"), default="budget",
                   help="map_change: stop before the budget once the predicted map moves less than --stop-tolerance "
                        "(mean |change| of mu_F) in each of --stop-window refits in a row, with at least 10 labels")
    p.add_argument("--stop-tolerance", type=_POSITIVE, default=0.002)
    p.add_argument("--stop-window", type=_number(int, 1, 1000), default=5)
    p.add_argument("--spacing", type=_number(float, 1, 50), default=5.0, help="candidate lattice spacing, mm")
    p.add_argument("--holdout", type=_number(int, 0, 30), default=0,
                   help="probe an N x N grid of held-out footholds first: the curve's MAE on measured labels too "
                        "(with --compare, probed once and shared)")
    p.add_argument("--dem", help="a DEM.npz (footprobe dem) instead of scanning: a rig without a depth camera")
    p.add_argument("--scan-frames", type=_number(int, 1, 10_000), default=10, help="depth frames of the scan")
    p.add_argument("--protocol", help="PROTOCOL.toml with ProbeProtocol fields")
    p.add_argument("--realtime", action="store_true", help="paced to the wall clock (as probe --realtime)")
    p.add_argument("--compare", action="store_true",
                   help="run every strategy (or --strategies) on the same terrain and seed, the grid with "
                        "--grid-budget probes: one log each (NAME-<strategy>.mcap) and the learning curves (NAME.png)")
    p.add_argument("--strategies", help="with --compare: a comma list (default: all)")
    p.add_argument("--grid-budget", type=_number(int, 1, 10_000), default=100, help="with --compare: the grid's probes")
    p.add_argument("-o", "--output", default="logs/explore.mcap")
    _add_force(p)
    _add_max_hours(p)
    _add_json(p)


@command("explore", "active exploration: choose each foothold to probe from the DEM and the labels so far",
         _explore_arguments)
def _cmd_explore(args: argparse.Namespace) -> int:
    from pathlib import Path

    from analysis.dem import Dem
    from analysis.exploration import ExploreParams
    from footprobe.explore import compare, explore_session, format_compare, format_explore

    cfg = _rig_config(args)
    params = ExploreParams(budget=args.budget, strategy=args.strategy, model=args.model, seed=args.seed or 0,
                           spacing_m=args.spacing * 1e-3, stop=args.stop, stop_tolerance=args.stop_tolerance,
                           stop_window=args.stop_window, holdout=args.holdout)
    protocol = _protocol(args)
    dem = Dem.load(args.dem) if args.dem else None
    inputs = _inputs(args)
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


def _scan_arguments(p: argparse.ArgumentParser) -> None:
    _add_virtual_rig_options(p)
    _add_live_options(p)
    _add_terrain(p)
    p.add_argument("--frames", type=_number(int, 1, 10_000), default=30)
    p.add_argument("-o", "--output", default="logs/scan.mcap")
    _add_force(p)
    _add_json(p)


@command("scan", "record a depth scan of the terrain", _scan_arguments)
def _cmd_scan(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rig.experiment import scan_session

    result = scan_session(_rig_config(args), Path(args.output), args.frames, live=_live(args), force=args.force,
                          inputs=_inputs(args))
    print(json.dumps(result, indent=2) if args.json else
          f"{result['frames']} depth frames ({100 * result['valid_fraction']:.1f}% of pixels see terrain) -> "
          f"{result['log']}")
    return 0


def _incline_arguments(p: argparse.ArgumentParser) -> None:
    _add_virtual_rig_options(p)
    _add_live_options(p)
    p.add_argument("--angles", default="0,10,20,30,40")
    p.add_argument("--cycles", type=_number(int, 1), default=100)
    p.add_argument("--protocol", help="PROTOCOL.toml with ProbeProtocol fields")
    p.add_argument("-o", "--output", default="logs/incline.mcap", help="the log; the box plot is beside it (.png)")
    _add_force(p)
    _add_max_hours(p)
    _add_json(p)


@command("incline", "the incline experiment of Fig. 6", _incline_arguments)
def _cmd_incline(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rig.experiment import incline_experiment

    cfg = _rig_config(args)
    try:
        angles = [float(a) for a in args.angles.split(",") if a.strip()]
    except ValueError:
        raise ValueError(f"--angles is a comma list of degrees, got {args.angles!r}") from None
    result = incline_experiment(cfg, angles, args.cycles, Path(args.output), _protocol(args), progress=not args.json,
                                live=_live(args), force=args.force, max_hours=args.max_hours, inputs=_inputs(args))
    if args.json:
        print(json.dumps({k: v for k, v in result.items()} | {"angles": [
            {k: v for k, v in a.items() if k != "mu_f_values"} for a in result["angles"]]}, indent=2))
        return 0
    print(f"incline experiment, simulated friction {result['friction']}: box plot -> {result['plot']}")
    print("  angle  cycles  mu_F median    IQR  outliers  mu median  expected mu_F  outcomes")
    for a in result["angles"]:
        fmt = lambda v: "    -" if v is None else f"{v:6.3f}"  # noqa: E731
        print(f"  {a['angle_deg']:5g}  {a['cycles']:6d}  {fmt(a['mu_f_median'])}      {fmt(a['mu_f_iqr'])}  "
              f"{a['outliers']:8d}  {fmt(a['mu_median'])}     {a['expected_mu_f']:6.3f}      {a['outcomes']}")
    return 0


def _campaign_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("campaign", nargs="?", help="CAMPAIGN.toml: terrains, frictions, seeds, footholds, protocol, mode")
    p.add_argument("-o", "--output", help="the campaign folder: one log per session and manifest.parquet")
    p.add_argument("--retry-failed", action="store_true", help="rerun the sessions the manifest says failed")
    p.add_argument("--report", metavar="DIR", help="write DIR/report.md (and report.png) from its manifest")
    _add_force(p)
    _add_engine(p)
    _add_json(p)


@command("campaign", "many probe sessions on Dask (local by default), resumable, with a manifest",
         _campaign_arguments)
def _cmd_campaign(args: argparse.Namespace) -> int:
    from pathlib import Path

    from footprobe.campaign import MANIFEST, CampaignConfig, run_campaign, write_report

    if args.report:
        print(f"campaign report -> {write_report(Path(args.report), force=args.force)}")
        return 0
    if not args.campaign or not args.output:
        raise ValueError("give CAMPAIGN.toml and -o DIR (or --report DIR)")
    campaign, out = CampaignConfig.load(args.campaign), Path(args.output)
    contents = [p for p in out.iterdir() if p.name != ".campaign.lock"] if out.is_dir() else []
    if out.exists() and (not out.is_dir() or (contents and not (out / MANIFEST).exists())):
        raise ValueError(f"{out} is not a campaign folder (no {MANIFEST}); choose a new or an earlier campaign's -o")
    result = run_campaign(campaign, out, args.workers, args.scheduler, args.retry_failed, progress=not args.json,
                          force=args.force)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        print(f"{result.sessions} sessions: {result.done} done, {result.failed} failed, {result.skipped} skipped "
              f"(done before) in {result.wall_time_s:.1f} s -> {result.manifest}")
    return 0 if result.failed == 0 else 1


def _demo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="logs/demo", help="report folder")
    p.add_argument("--footholds", default="grid:10x10", help="the blocks session's footholds (grid:6x6 is quicker)")
    p.add_argument("--incline-cycles", type=_number(int, 1), default=2)
    p.add_argument("--force", action="store_true", help="replace an earlier demo's report in --out")


@command("demo", "the end-to-end demo on the virtual rig (what `make demo` runs)", _demo_arguments)
def _cmd_demo(args: argparse.Namespace) -> int:
    from footprobe.demo import run_demo

    return run_demo(args.out, footholds=args.footholds, incline_cycles=args.incline_cycles, force=args.force)


def _dem_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="a log, or a campaign folder (one DEM per session)")
    p.add_argument("-o", "--output", help="the DEM (.npz is added if missing; default logs/dem.npz); for a "
                                          "campaign, the folder (default DIR/dem)")
    _add_force(p)
    _add_engine(p)
    p.add_argument("--cell", type=_POSITIVE, default=1.0, help="cell size, mm")
    p.add_argument("--extent", help="x_min,x_max,y_min,y_max in m (default: -0.15,0.15,-0.15,0.15)")
    p.add_argument("--png", action="store_true", help="also write an image beside the .npz")
    _add_json(p)


@command("dem", "a 1 mm elevation map from a log's depth frames (and its error, if simulated)", _dem_arguments)
def _cmd_dem(args: argparse.Namespace) -> int:
    from pathlib import Path

    from analysis.dem import DemParams, dem_report

    params = DemParams(cell_size_m=args.cell * 1e-3, extent_m=_extent(args.extent)) if args.extent else \
        DemParams(cell_size_m=args.cell * 1e-3)
    if Path(args.log).is_dir():
        from functools import partial

        from footprobe.campaign import campaign_logs, dem_one, fan_out, per_log_outputs

        logs, out = campaign_logs(Path(args.log)), Path(args.output or Path(args.log) / "dem")
        per_log_outputs(logs, out, ".npz", args.force)
        done = fan_out(partial(dem_one, out_dir=out, params=params, png=args.png, force=args.force), logs,
                       args.workers, args.scheduler)
        return _print_fan_out(args, done, lambda r: f"DEM {r['dem']['shape'][1]} x {r['dem']['shape'][0]}")
    report = dem_report(args.log, args.output or "logs/dem.npz", params, png=args.png, force=args.force)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    d = report["dem"]
    print(f"DEM {d['shape'][1]} x {d['shape'][0]} cells of {d['cell_size_m'] * 1e3:g} mm from {d['frames']} frames: "
          f"{100 * d['measured_fraction']:.1f}% measured, {d['filled_cells']} cells filled, "
          f"{100 * d['hole_fraction']:.2f}% holes -> {report['output']}")
    e = report.get("error")
    if e:
        print(f"vs ground truth{' after ICP' if e['icp']['aligned'] else ''}: RMSE {e['rmse_m'] * 1e3:.2f} mm "
              f"(unaligned {e['rmse_unaligned_m'] * 1e3:.2f}), "
              f"p95 {e['p95_abs_error_m'] * 1e3:.2f} mm, "
              + (f"ICP shift {e['icp']['translation_mm']} mm" if e["icp"]["aligned"] else
                 "not aligned (the area is too small or too flat for ICP: the errors are unaligned)")
              + (f"; probed area: coverage {100 * e['coverage_probed']:.1f}%, RMSE {e['rmse_probed_m'] * 1e3:.2f} mm"
                 if "coverage_probed" in e else ""))
    return 0


def _extent(text: str) -> tuple[float, float, float, float]:
    try:
        x0, x1, y0, y1 = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--extent is x_min,x_max,y_min,y_max in metres, got {text!r}") from None
    if not all(math.isfinite(v) for v in (x0, x1, y0, y1)):
        raise ValueError(f"--extent must be finite, got {text!r}")
    return x0, x1, y0, y1


def _label_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="a log, or a campaign folder (one labels file per session)")
    p.add_argument("-o", "--output", help="default logs/labels.parquet; for a campaign, the folder DIR/labels")
    _add_force(p)
    p.add_argument("--tolerance", type=_number(float, 0), default=0.03,
                   help="|offline - online| mu_F counted as agreeing")
    _add_engine(p)
    _add_json(p)


@command("label", "offline mu_F labels of every probe, recomputed from the raw streams", _label_arguments)
def _cmd_label(args: argparse.Namespace) -> int:
    from functools import partial
    from pathlib import Path

    from analysis.labels import format_labels, label_log, summary_json, write_labels
    from contract.output import check_output

    if Path(args.log).is_dir():
        from footprobe.campaign import campaign_logs, fan_out, label_one, per_log_outputs

        logs, out = campaign_logs(Path(args.log)), Path(args.output or Path(args.log) / "labels")
        per_log_outputs(logs, out, ".parquet", args.force)
        done = fan_out(partial(label_one, out_dir=out, tolerance=args.tolerance, force=args.force), logs,
                       args.workers, args.scheduler)
        return _print_fan_out(args, done, lambda s: f"{s['probes']} probes, {len(s['disagreements'])} disagree")
    args.output = args.output or "logs/labels.parquet"
    check_output(args.output, [args.log], args.force)  # before reading: a refused output costs no time
    labels, summary = label_log(args.log, mu_tolerance=args.tolerance)
    write_labels(labels, args.output, [args.log], args.force)
    summary["output"] = args.output
    print(summary_json(summary) if args.json else format_labels(summary) + f"\n-> {args.output}")
    return 0


def _predict_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--train", nargs="+", required=True,
                   help="probe session logs whose labels are learnt, or campaign folders (their done sessions)")
    p.add_argument("--target", required=True, help="a log (a training one: half split) or a dem.npz")
    p.add_argument("--k", default="auto", help="cluster count, or auto (chosen by --index)")
    p.add_argument("--features", default="F2", help="F1, F2, F3 or a comma list")
    p.add_argument("--method", choices=("kmeans", "kmedoids", "kmedoids-paper", "fcm"), default="kmeans")
    p.add_argument("--index", choices=("DI", "CH", "S", "DB"), default="DI", help="validity index choosing k")
    p.add_argument("--seed", type=int, default=0, help="seed of the half split")
    p.add_argument("--surface", choices=("foot", "terrain"), default="foot",
                   help="describe the DEM as the ball foot meets it, or the bare DEM (the paper)")
    p.add_argument("--model", action="append", choices=(*_MODELS, "all"),
                   help="predictor to run and compare (repeatable; all: every one); cluster, the paper's, always runs")
    p.add_argument("-o", "--output", default="logs/prediction.npz", help="the prediction (.npz is added if missing)")
    p.add_argument("--png", help="figure path (default: beside the output)")
    _add_force(p)
    _add_engine(p)
    _add_json(p)


@command("predict", "near-to-far: cluster footholds, label clusters, predict mu_F", _predict_arguments)
def _cmd_predict(args: argparse.Namespace) -> int:
    from analysis.predict import PredictParams, format_prediction
    from footprobe.campaign import predict_campaigns

    try:
        k = None if args.k == "auto" else int(args.k)
    except ValueError:
        raise ValueError(f"--k is a cluster count or auto, got {args.k!r}") from None
    params = PredictParams(features=tuple(args.features.split(",")), method=args.method, k=k, index=args.index,
                           split_seed=args.seed, surface=args.surface, models=tuple(args.model or ("cluster",)))
    prediction, out, png = predict_campaigns(args.train, args.target, params, args.output, args.png, args.force,
                                             args.workers, args.scheduler)
    if args.json:
        print(json.dumps(prediction.as_dict() | {"output": str(out), "png": str(png)}, indent=2))
    else:
        print(format_prediction(prediction) + f"\n-> {out}, {png}")
    return 0


def _replay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log")
    p.add_argument("--save", help="write this .rrd (and do not open a viewer)")
    _add_force(p)
    p.add_argument("--serve", action="store_true", help="serve the web viewer on 127.0.0.1 and print its URL")
    p.add_argument("--web-port", type=_PORT, default=9090, help="the web viewer's page")
    p.add_argument("--grpc-port", type=_PORT, default=9876, help="the port the page reads the recording from")
    p.add_argument("--prediction", help="a prediction.npz from `footprobe predict` to show beside the DEM")
    p.add_argument("--full-rate", action="store_true",
                   help="plot every sample (default: at most 100 rows/s per plot, each bin's minimum and maximum "
                        "kept; a tenth of the size)")


@command("replay", "replay a log in rerun (the viewer, a saved .rrd, or a local web viewer)", _replay_arguments)
def _cmd_replay(args: argparse.Namespace) -> int:
    from analysis.replay import replay_and_view

    return replay_and_view(args.log, args.save, args.prediction, args.force, serve=args.serve,
                           web_port=args.web_port, grpc_port=args.grpc_port, full_rate=args.full_rate,
                           say=lambda line: print(line, flush=True))


def _check_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", required=True, help="a hardware-mode RIG.toml")
    p.add_argument("--duration", type=_POSITIVE, default=2.0, help="seconds of streaming per device (default 2)")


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


def _calibrate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", required=True, help="the RIG.toml whose [depth] T_world_camera is calibrated")
    p.add_argument("--scan", required=True, help="a log with the camera's depth frames (footprobe scan)")
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--touches", help="CSV with columns u, v, x, y, z: a pixel of the scan and the world point "
                                       "the tracked foot touched there; three or more rows")
    how.add_argument("--plane", action="store_true", help="fit the flat surface the scan sees: tilt and height "
                                                          "only (yaw, x and y stay the rig's)")
    p.add_argument("--plane-z", type=float, default=0.0, help="the surface's measured world height, m (default 0)")
    p.add_argument("--accept-far", action="store_true",
                   help="write a fit more than 20 deg or 200 mm from the rig's transform (the camera was moved)")
    p.add_argument("-o", "--output", required=True, help="the calibrated RIG.toml to write")
    _add_force(p)
    _add_json(p)


@command("calibrate-camera", "the depth camera's extrinsic from a scan and touched points (or a plane)",
         _calibrate_arguments)
def _cmd_calibrate_camera(args: argparse.Namespace) -> int:
    from pathlib import Path

    from footprobe.calibrate import calibrate_camera

    fit, prior, out = calibrate_camera(Path(args.rig), Path(args.scan), Path(args.output), force=args.force,
                                       touches=Path(args.touches) if args.touches else None, plane_z=args.plane_z,
                                       accept_far=args.accept_far)
    angle, shift = fit.change_from(prior)
    summary = {"method": fit.method, "rms_mm": round(fit.rms_m * 1e3, 3),
               "max_mm": round(float(fit.residuals_m.max()) * 1e3, 3), **fit.details,
               "change_deg": round(angle, 3), "change_mm": round(shift * 1e3, 2),
               "T_world_camera": fit.T_world_camera.round(6).tolist(), "rig": str(out)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{fit.method}: residual rms {summary['rms_mm']} mm, max {summary['max_mm']} mm; "
              f"{angle:.2f} deg and {shift * 1e3:.1f} mm from the rig's transform -> {out}")
    return 0


def _build_parser() -> _Parser:
    parser = _Parser(prog="footprobe", description="Haptic foothold probing toolkit.",
                     epilog="Outputs: no command replaces an existing file without --force, or ever writes over one "
                            "of its inputs; every output is written to a temporary file and renamed into place "
                            "once complete. A session's log is NAME.partial until it is closed.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging; with an error, its traceback too")
    parser.add_argument("--traceback", action="store_true", help="print the full traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    for name, help_text, arguments, handler in _COMMANDS:
        p = sub.add_parser(name, help=help_text)
        arguments(p)
        p.set_defaults(handler=handler)
    parser.commands = sub.choices
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    headless_default()  # before anything imports MuJoCo
    parser = _build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # argparse leaves these to the top-level parser; the command's own help is the one to point to
        parser.commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    args.traceback = args.traceback or args.verbose
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    for noisy in ("matplotlib", "OpenGL"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    # started in the background (`&`, nohup), a process inherits SIGINT ignored: footprobe still stops cleanly
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, interrupted)
    try:
        return args.handler(args)
    except ValidationError as exc:
        from rig.config import describe

        if args.traceback:
            traceback.print_exc()
        print(f"footprobe {args.command}: error: {describe(exc)}", file=sys.stderr)
        return 2
    except (*REPORTED, ValueError, OSError, TimeoutError) as exc:
        if args.traceback:
            traceback.print_exc()
        message = " ".join(str(exc).split())  # one line, whatever a library put in its message
        print(f"footprobe {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        sigterm = isinstance(exc, Terminated)
        print(f"footprobe {args.command}: interrupted" + (" (SIGTERM)" if sigterm else ""), file=sys.stderr)
        return 128 + (signal.SIGTERM if sigterm else signal.SIGINT)


if __name__ == "__main__":
    sys.exit(main())
