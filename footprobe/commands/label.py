"""`footprobe label`: offline mu_F labels of every probe, recomputed from the raw streams."""

from __future__ import annotations

import argparse
from pathlib import Path

from footprobe.commands import command
from footprobe.options import add_engine, add_force, add_json, number, print_fan_out


def _label_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="a log, or a campaign folder (one labels file per session)")
    p.add_argument("-o", "--output", help="default logs/labels.parquet; for a campaign, the folder DIR/labels")
    add_force(p)
    p.add_argument("--tolerance", type=number(float, 0), default=0.03,
                   help="|offline - online| mu_F counted as agreeing")
    add_engine(p)
    add_json(p)


@command("label", "offline mu_F labels of every probe, recomputed from the raw streams", _label_arguments)
def _cmd_label(args: argparse.Namespace) -> int:
    from analysis.labels import format_labels, label_log, summary_json, write_labels
    from contract.output import check_output

    if Path(args.log).is_dir():
        from footprobe.fanout import label_campaign

        done = label_campaign(Path(args.log), args.output, args.tolerance, args.force, args.workers, args.scheduler)
        return print_fan_out(args, done, lambda s: f"{s['probes']} probes, {len(s['disagreements'])} disagree")
    args.output = args.output or "logs/labels.parquet"
    check_output(args.output, [args.log], args.force)  # before reading: a refused output costs no time
    labels, summary = label_log(args.log, mu_tolerance=args.tolerance)
    write_labels(labels, args.output, [args.log], args.force)
    summary["output"] = args.output
    print(summary_json(summary) if args.json else format_labels(summary) + f"\n-> {args.output}")
    return 0
