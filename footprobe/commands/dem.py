"""`footprobe dem`: a 1 mm elevation map from a log's depth frames (and its error, if simulated)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from footprobe.commands import command
from footprobe.options import POSITIVE, add_engine, add_force, add_json, print_fan_out


def _dem_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="a log, or a campaign folder (one DEM per session)")
    p.add_argument("-o", "--output", help="the DEM (.npz is added if missing; default logs/dem.npz); for a "
                                          "campaign, the folder (default DIR/dem)")
    add_force(p)
    add_engine(p)
    p.add_argument("--cell", type=POSITIVE, default=1.0, help="cell size, mm")
    p.add_argument("--extent", help="x_min,x_max,y_min,y_max in m (default: -0.15,0.15,-0.15,0.15)")
    p.add_argument("--png", action="store_true", help="also write an image beside the .npz")
    add_json(p)


@command("dem", "a 1 mm elevation map from a log's depth frames (and its error, if simulated)", _dem_arguments)
def _cmd_dem(args: argparse.Namespace) -> int:
    from analysis.dem import DemParams, dem_report

    params = DemParams(cell_size_m=args.cell * 1e-3, extent_m=_extent(args.extent)) if args.extent else \
        DemParams(cell_size_m=args.cell * 1e-3)
    if Path(args.log).is_dir():
        from footprobe.fanout import dem_campaign

        done = dem_campaign(Path(args.log), args.output, params, args.png, args.force, args.workers, args.scheduler)
        return print_fan_out(args, done, lambda r: f"DEM {r['dem']['shape'][1]} x {r['dem']['shape'][0]}")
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
