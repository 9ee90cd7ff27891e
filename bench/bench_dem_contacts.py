"""How far the forward model's geometry on a scanned DEM is from the ground truth's, without labels (#37): on
300 random footholds of `natural` and `blocks`, the forward model at the simulator's friction on the DEM of a
scan of N frames against `forward_oracle` (the contacts of the surface the simulated ball meets), at each
contact scale; and the same on the noise-free terrain, so that what the depth noise costs and what the DEM's
resolution costs are apart.

    .venv/bin/python bench/bench_dem_contacts.py [--data logs/dem_contacts] [--frames 10,30,100]

Each scan is a one-probe session (`footprobe probe --footholds grid:1x1 --scan-frames N`), kept in `--data`.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCALES = ((0.002, 5e-4), (0.004, 1e-3), (0.006, 1e-3), (0.008, 1e-3))


def scan(data: Path, terrain: str, frames: int) -> Path:
    out = data / f"{terrain}-{frames}.mcap"
    if not out.exists():
        data.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "footprobe", "probe", "--terrain", terrain, "--footholds", "grid:1x1",
                        "--scan-frames", str(frames), "-o", str(out)], check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=ROOT / "logs" / "dem_contacts")
    ap.add_argument("--frames", default="10,30,100")
    ap.add_argument("--footholds", type=int, default=300)
    args = ap.parse_args()
    from analysis.dem import dem_from_log, terrain_dem
    from analysis.footholds import ground_truth, log_truth
    from analysis.forward import SIM_CONTACT_TOLERANCE_M, foothold_contacts, forward_mu_f
    from analysis.prediction import PredictParams
    from contract.probemaths import ProbeProtocol
    from logformat.reader import Log

    frames = [int(f) for f in args.frames.split(",")]
    xy = np.random.default_rng(0).uniform(-0.10, 0.10, (args.footholds, 2))
    protocol = ProbeProtocol()
    for terrain in ("natural", "blocks"):
        logs = {n: scan(args.data, terrain, n) for n in frames}
        first = logs[frames[0]]
        truth = log_truth(first, PredictParams())
        assert truth is not None
        with Log.open(first) as log:
            exact = terrain_dem(ground_truth(log))
        ball = truth.contact_surface
        oracle = forward_mu_f(foothold_contacts(ball, xy, tolerance=SIM_CONTACT_TOLERANCE_M, cell_m=ball.cell_size,
                                                settle_mu=truth.friction), truth.friction, protocol)
        print(f"== {terrain}: |forward at mu {truth.friction:g} - forward_oracle| over {len(xy)} footholds "
              f"(placed: the share both place)")
        print(f"{'surface':28s} " + " ".join(f"{1e3 * c:g}/{1e3 * t:g} mm".rjust(16) for c, t in SCALES))
        surfaces = [("noise-free terrain, 1 mm", exact)] + [(f"DEM of {n} frames", dem_from_log(p))
                                                             for n, p in logs.items()]
        for name, dem in surfaces:
            cells = []
            for cell, tolerance in SCALES:
                mu = forward_mu_f(foothold_contacts(dem, xy, tolerance=tolerance, cell_m=cell), truth.friction,
                                  protocol)
                ok = np.isfinite(mu) & np.isfinite(oracle)
                cells.append(f"{np.mean(np.abs(mu - oracle)[ok]):.4f} ({ok.mean():.0%})".rjust(16))
            print(f"{name:28s} " + " ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
