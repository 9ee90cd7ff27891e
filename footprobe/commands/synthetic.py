"""`footprobe synthetic`: the paper's Tables I/II and Fig. 5 on the synthetic footholds."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from footprobe.commands import command
from footprobe.options import add_force, add_json, number


def _synthetic_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--features", choices=("F1", "F2", "F3"), default="F2")
    p.add_argument("--method", choices=("kmeans", "kmedoids", "kmedoids-paper", "fcm"),
                   help="one method only (default: kmeans for Table I and fcm for Table II)")
    p.add_argument("--k", default="3..9", help="cluster counts: 3..9, 3,5,7 or 6")
    p.add_argument("--variations", type=number(int, 1, 1000), default=8, help="variations per shape")
    p.add_argument("--noise", type=number(float, 0, 100), default=0.2, help="white noise, mm")
    p.add_argument("--reading", choices=("robust", "paper"), default="robust",
                   help="paper: 90° rotations and F2 of the raw heights above a base; robust: any angle, h - min "
                        "(analysis.study.Reading)")
    p.add_argument("--rotation", choices=("any", "quarter", "none"), help="override the reading's rotations")
    p.add_argument("--scale", choices=("range", "standard", "none"), default="range",
                   help="feature scaling before clustering (range: as the MATLAB toolbox)")
    p.add_argument("--seed", type=int, default=0)
    add_json(p)
    add_force(p)
    p.add_argument("--out", default="logs/synthetic", help="folder for the silhouette plots")


@command("synthetic", "the paper's Tables I/II and Fig. 5 on the synthetic footholds", _synthetic_arguments)
def _cmd_synthetic(args: argparse.Namespace) -> int:
    from analysis.study import (
        READINGS,
        parse_ks,
        shape_recovery,
        silhouette_figures,
        silhouette_paths,
        synthetic_study,
    )
    from analysis.tables import PAPER_TABLES, format_sweep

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
    for sw in sweeps:
        name = PAPER_TABLES.get(sw.method, sw.method)
        print(format_sweep(sw, f"{name}: {sw.method} on the synthetic footholds, {sw.features} ({sw.scale} scaling, "
                               f"{reading.name} reading)"))
        print()
    print("Fig. 5, adjusted Rand index of K-means k = 6 against the true shapes: "
          + ", ".join(f"{k} {v:.2f}" for k, v in ari.items()))
    print("silhouette plots (Fig. 5): " + ", ".join(str(p) for p in figures))
    return 0
