"""Logs-to-predictions benchmarks: DEM fusion, offline labelling and the near-to-far sweep.

    .venv/bin/python bench/bench_pipeline.py

Baselines measured in the same run: the DEM against scipy's `binned_statistic_2d` median of the raw
back-projected points of every frame (the obvious way to write it); the label pass against reading the
same topics with every field; the prediction sweep is reported per k. No goal was set for these (issue #6);
the point is that a 100-probe session is labelled, mapped and predicted in about a minute.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.dem import DemParams, back_project, dem_error, dem_from_frames, ground_truth
from analysis.labels import label_log
from analysis.predict import run
from analysis.prediction import PredictParams
from logformat.reader import Log
from rig.config import RigConfig, SimConfig
from rig.experiment import parse_footholds, probe_session


def dem_bench(log_path: Path) -> None:
    from scipy.stats import binned_statistic_2d

    with Log.open(log_path) as log:
        frames = list(log.depth_frames())
        truth = ground_truth(log)
    params = DemParams()
    t = time.perf_counter()
    dem = dem_from_frames(frames, params)
    ours = time.perf_counter() - t
    t = time.perf_counter()
    pts = np.concatenate([back_project(f, params) for f in frames])
    x0, x1, y0, y1 = params.extent_m
    edges_x = np.linspace(x0 - 5e-4, x1 + 5e-4, 302)
    edges_y = np.linspace(y0 - 5e-4, y1 + 5e-4, 302)
    median, *_ = binned_statistic_2d(pts[:, 1], pts[:, 0], pts[:, 2], "median", bins=[edges_y, edges_x])
    naive = time.perf_counter() - t
    naive_dem = type(dem)(median, 1e-3, (x0, y0))
    e_ours, e_naive = dem_error(dem, truth), dem_error(naive_dem, truth)
    print(f"DEM from {len(frames)} frames: {ours:.2f} s, RMSE {e_ours['rmse_m'] * 1e3:.2f} mm, coverage "
          f"{100 * e_ours['coverage']:.1f}%; binned median of raw points: {naive:.2f} s, RMSE "
          f"{e_naive['rmse_m'] * 1e3:.2f} mm, coverage {100 * e_naive['coverage']:.1f}% "
          f"-> {naive / ours:.2f}x the time, {e_naive['rmse_m'] / e_ours['rmse_m']:.2f}x the error")


def label_bench(log_path: Path) -> None:
    t = time.perf_counter()
    labels, summary = label_log(log_path)
    ours = time.perf_counter() - t
    t = time.perf_counter()
    with Log.open(log_path) as log:
        for topic in ("/ft/wrench", "/drives/state", "/tracker/markers"):
            log.series(topic)
    every_field = time.perf_counter() - t
    print(f"offline labels of {len(labels)} probes: {ours:.2f} s ({summary['agree']} agree with the rig); reading "
          f"the same three topics with every field takes {every_field:.2f} s alone -> {every_field / ours:.2f}x")


def predict_bench(log_path: Path) -> None:
    t = time.perf_counter()
    prediction, _ = run([log_path], log_path, PredictParams())
    total = time.perf_counter() - t
    print(f"predict (footholds, sweep k = 2..30, map of {prediction.mu_map.size} cells): {total:.2f} s, chosen k "
          f"{prediction.k}, MAE {prediction.mae:.3f} vs global mean {prediction.global_mean_mae:.3f}")


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        log_path = Path(d) / "blocks.mcap"
        cfg = RigConfig(sim=SimConfig(terrain="blocks", friction=0.8))
        probe_session(cfg, parse_footholds("grid:4x4"), log_path, scan_frames=10, progress=False)
        dem_bench(log_path)
        label_bench(log_path)
        predict_bench(log_path)


if __name__ == "__main__":
    main()
