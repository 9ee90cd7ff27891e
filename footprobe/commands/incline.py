"""`footprobe incline`: the incline experiment of Fig. 6."""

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
    add_virtual_rig_options,
    live_config,
    named_inputs,
    number,
    protocol_of,
    rig_config,
)


def _incline_arguments(p: argparse.ArgumentParser) -> None:
    add_virtual_rig_options(p)
    add_live_options(p)
    p.add_argument("--angles", default="0,10,20,30,40")
    p.add_argument("--cycles", type=number(int, 1), default=100)
    p.add_argument("--protocol", help="PROTOCOL.toml with ProbeProtocol fields")
    p.add_argument("-o", "--output", default="logs/incline.mcap", help="the log; the box plot is beside it (.png)")
    add_force(p)
    add_max_hours(p)
    add_json(p)


@command("incline", "the incline experiment of Fig. 6", _incline_arguments)
def _cmd_incline(args: argparse.Namespace) -> int:
    from rig.experiment import incline_experiment

    cfg = rig_config(args)
    try:
        angles = [float(a) for a in args.angles.split(",") if a.strip()]
    except ValueError:
        raise ValueError(f"--angles is a comma list of degrees, got {args.angles!r}") from None
    result = incline_experiment(cfg, angles, args.cycles, Path(args.output), protocol_of(args), progress=not args.json,
                                live=live_config(args), force=args.force, max_hours=args.max_hours,
                                inputs=named_inputs(args))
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
