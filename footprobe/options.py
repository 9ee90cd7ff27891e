"""Option groups and argument types the subcommands share: numbers that refuse inf and NaN, the rig and its
overrides, the live view, the engine, --json and --force; and what a command names as its inputs.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from contract.probemaths import ProbeProtocol
    from rig.config import RigConfig
    from rig.live import LiveConfig


def number(kind: type, low: float | None = None, high: float | None = None, low_open: bool = False) -> Callable:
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


POSITIVE = number(float, 0, low_open=True)
PORT = number(int, 1, 65535)


def named_inputs(args: argparse.Namespace) -> list[Path]:
    """Every file the command line names for a session to read (the rig TOML, the footholds CSV, the protocol,
    a terrain or DEM .npz); with RigConfig.files(), what the rig file names. No output may be one of them, with
    --force or without."""

    named = (getattr(args, name, None) for name in ("rig", "footholds", "protocol", "terrain", "dem"))
    return [Path(n) for n in named if n and Path(n).is_file()]


def rig_config(args: argparse.Namespace) -> RigConfig:
    from rig.config import RigConfig
    from rig.session import apply_overrides

    return apply_overrides(RigConfig.load(args.rig), friction=args.friction, seed=args.seed,
                           terrain=getattr(args, "terrain", None))


def live_config(args: argparse.Namespace) -> LiveConfig | None:
    if not args.live:
        return None
    from rig.live import LiveConfig

    ports = {"port": args.live_port, "grpc_port": args.live_grpc_port}
    return LiveConfig(kind=args.live, **{k: v for k, v in ports.items() if v is not None})


def add_live_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--live", nargs="?", const="foxglove", choices=("foxglove", "rerun"),
                   help="watch the session as it runs: Foxglove's WebSocket server (ws://127.0.0.1:8765, the "
                        "default) or rerun (a viewer, or the web viewer on 127.0.0.1:9090 without a display)")
    p.add_argument("--live-port", type=PORT, help="port of the live view (foxglove 8765, rerun web viewer 9090)")
    p.add_argument("--live-grpc-port", type=PORT, help="rerun: the gRPC port its viewers connect to (9876)")


def add_engine(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=number(int, 1, 1024), help="Dask worker processes (default: one per core)")
    p.add_argument("--scheduler", help="a running Dask scheduler, tcp://HOST:8786 (default: a local cluster)")


def print_fan_out(args: argparse.Namespace, results: list[dict], describe: Callable[[dict], str]) -> int:
    if args.json:
        print(json.dumps(results, indent=2, default=str))
        return 0
    for r in results:
        print(f"{describe(r)} -> {r['output']}")
    print(f"{len(results)} logs")
    return 0


def add_json(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="machine-readable output")


def add_terrain(p: argparse.ArgumentParser) -> None:
    p.add_argument("--terrain", help="flat, incline:<deg>, blocks[:<cm>], natural or FILE.npz")


def add_force(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true", help="replace an existing output (never an input)")


def add_max_hours(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-hours", type=POSITIVE, default=2.0,
                   help="refuse a session whose probes could take longer than this in rig time (default 2)")


def add_virtual_rig_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", default="virtual",
                   help="'virtual' (in-process simulation, mode sim), 'twin' (the wire-level twin) or a RIG.toml "
                        "(its mode: hardware, twin or sim)")
    p.add_argument("--friction", type=POSITIVE, help="override the simulated friction coefficient")
    p.add_argument("--seed", type=int, help="noise seeds, for reproducible runs")


def protocol_of(args: argparse.Namespace) -> ProbeProtocol:
    from contract.probemaths import ProbeProtocol

    return ProbeProtocol.load(args.protocol) if args.protocol else ProbeProtocol()
