"""`footprobe replay`: replay a log in rerun (the viewer, a saved .rrd, or a local web viewer)."""

from __future__ import annotations

import argparse

from footprobe.commands import command
from footprobe.options import PORT, add_force


def _replay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log")
    p.add_argument("--save", help="write this .rrd (and do not open a viewer)")
    add_force(p)
    p.add_argument("--serve", action="store_true", help="serve the web viewer on 127.0.0.1 and print its URL")
    p.add_argument("--web-port", type=PORT, default=9090, help="the web viewer's page")
    p.add_argument("--grpc-port", type=PORT, default=9876, help="the port the page reads the recording from")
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
