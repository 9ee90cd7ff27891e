"""`footprobe predict`: near-to-far: cluster footholds, label clusters, predict mu_F."""

from __future__ import annotations

import argparse
import json

from analysis.choices import MODELS
from footprobe.commands import command
from footprobe.options import add_engine, add_force, add_json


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
    p.add_argument("--contact-scale", choices=("cv", "fixed"), default="cv",
                   help="the forward models' contacts on the DEM: their scale chosen by cross-validation inside the "
                        "training footholds (cv), or the fixed 6 mm blocks and 1 mm tolerance")
    p.add_argument("--model", action="append", choices=(*MODELS, "all"),
                   help="predictor to run and compare (repeatable; all: every one); cluster, the paper's, always runs")
    p.add_argument("-o", "--output", default="logs/prediction.npz", help="the prediction (.npz is added if missing)")
    p.add_argument("--png", help="figure path (default: beside the output)")
    add_force(p)
    add_engine(p)
    add_json(p)


@command("predict", "near-to-far: cluster footholds, label clusters, predict mu_F", _predict_arguments)
def _cmd_predict(args: argparse.Namespace) -> int:
    from analysis.prediction import PredictParams, format_prediction
    from footprobe.fanout import predict_campaigns

    try:
        k = None if args.k == "auto" else int(args.k)
    except ValueError:
        raise ValueError(f"--k is a cluster count or auto, got {args.k!r}") from None
    params = PredictParams(features=tuple(args.features.split(",")), method=args.method, k=k, index=args.index,
                           split_seed=args.seed, surface=args.surface, models=tuple(args.model or ("cluster",)),
                           contact_scale=args.contact_scale)
    prediction, out, png = predict_campaigns(args.train, args.target, params, args.output, args.png, args.force,
                                             args.workers, args.scheduler)
    if args.json:
        print(json.dumps(prediction.as_dict() | {"output": str(out), "png": str(png)}, indent=2))
    else:
        print(format_prediction(prediction) + f"\n-> {out}, {png}")
    return 0
