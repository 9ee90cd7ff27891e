"""`footprobe cluster`: validity sweep over k on any feature table (.csv or .parquet)."""

from __future__ import annotations

import argparse
import json
import sys

from footprobe.commands import command
from footprobe.options import add_json


def _cluster_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("table")
    p.add_argument("--method", choices=("kmeans", "kmedoids", "kmedoids-paper", "fcm"), default="kmeans")
    p.add_argument("--k", default="3..9")
    p.add_argument("--scale", choices=("range", "standard", "none"), default="range")
    p.add_argument("--seed", type=int, default=0)
    add_json(p)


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
