"""Prediction benchmarks (issue #13): every model's accuracy on the virtual rig's sessions, and every
model end to end on a 1 m² map at 1 mm.

    .venv/bin/python bench/bench_predict.py [--quick] [--data logs/bench] [--contact-scale cv|fixed|both] [--no-map]

The sessions (`natural`: a 15x15 grid over ±0.10 m in two chessboard sessions; `blocks`: the demo's
10x10) are probed into `--data` the first time (~3 min) and reused afterwards.

Goals (#13, then #26 for the forward model, then #37; means over 4 split seeds, natural with both targets):
- natural: the best non-oracle model's MAE <= 0.08 and <= 1.25x the oracle's; #26: <= 0.05, and
  `forward_oracle` <= 0.04;
- blocks: the best model no worse than the cluster method's 0.046; #26: the best non-oracle <= 0.035, and
  `forward_oracle` <= 0.05;
- #26: the friction the physics-based models fit within 0.03 of the simulated one (0.8);
- the 1e6-cell map: the time per model, beside the features' own time (the baseline of the same run); #26:
  the forward model's map <= 10 s;
- #37: the best non-oracle model (every tested foothold, with its fallback) <= 1.25x `forward_oracle`, `forward`
  no worse than `physics` by more than the split seeds' spread, no foothold unpredicted, and the 90% intervals
  covering 87-93% of the tested footholds pooled over the splits, with their median width.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def sessions(data: Path) -> dict[str, Path]:
    data.mkdir(parents=True, exist_ok=True)
    xs = np.linspace(-0.10, 0.10, 15)
    grid = [(f"g{i:02d}_{j:02d}", x, y) for i, x in enumerate(xs) for j, y in enumerate(xs)]
    jobs = {}
    for name, parity in (("A", 0), ("B", 1)):
        csv = data / f"{name}.csv"
        if not csv.exists():
            csv.write_text("id,x,y\n" + "".join(f"{g},{x:.4f},{y:.4f}\n" for n, (g, x, y) in enumerate(grid)
                                                 if (n // 15 + n % 15) % 2 == parity))
        jobs[name] = ["--terrain", "natural", "--footholds", str(csv)]
    jobs["blocks"] = ["--terrain", "blocks", "--footholds", "grid:10x10"]
    logs = {name: data / f"{name}.mcap" for name in jobs}
    todo = [subprocess.Popen([sys.executable, "-m", "footprobe", "probe", *args, "-o", str(logs[name])],
                             stdout=subprocess.DEVNULL) for name, args in jobs.items() if not logs[name].exists()]
    for proc in todo:
        if proc.wait():
            raise SystemExit("a probe session failed")
    return logs


def accuracy(logs: dict[str, Path], seeds: int, contact_scale: str = "cv") -> tuple[list, object]:
    from analysis.choices import ORACLES
    from analysis.footholds import log_footholds, make_split
    from analysis.predict import calibrate_models, near_to_far, set_contact_scale
    from analysis.predict import fit_models as fit_others
    from analysis.prediction import PredictParams

    params = PredictParams(models=("all",), contact_scale=contact_scale)
    print(f"== the forward models' contacts on the DEM: contact_scale = {contact_scale}")
    cases = {"natural": ([logs["A"], logs["B"]], (0, 1)), "blocks": ([logs["blocks"]], (0,))}
    natural_parts = None
    for terrain, (paths, targets) in cases.items():
        parts = [log_footholds(p, params)[0] for p in paths]
        natural_parts = natural_parts or parts
        scores: dict[str, list[float]] = {}
        fitted: dict[str, list[float]] = {}
        calib: dict[str, dict[str, list]] = {}
        chosen: list[str] = []
        pooled: dict[str, list[np.ndarray]] = {"mu": []}
        for seed in range(seeds):
            for t in targets:
                split = make_split(parts, None, t, seed)
                prediction, cluster = near_to_far(split, params)
                scale = set_contact_scale(split, params)
                chosen.append(f"{1e3 * scale['cell_m']:g}/{1e3 * scale['tolerance_m']:g} mm")
                models = {"cluster": cluster} | fit_others(split, prediction, params)
                calibrate_models(split, prediction, models, params)
                pooled["mu"].append(split.test.mu)
                for name, pred in prediction.filled_preds.items():
                    pooled.setdefault(name, []).append(np.asarray(pred, dtype=float))
                for m in prediction.models:
                    scores.setdefault(m["name"], []).append(m["mae"])
                    if "friction" in m:
                        fitted.setdefault(m["name"], []).append(m["friction"])
                    c = calib.setdefault(m["name"], {"covered": [], "width": [], "unknown": [], "all": []})
                    lower, upper = prediction.test_bounds[m["name"]]
                    c["covered"] += list((split.test.mu >= lower) & (split.test.mu <= upper))
                    c["width"] += list(upper - lower)
                    c["unknown"].append(m["unknown_fraction"])
                    c["all"].append(m["mae_with_fallback"])
        oracle = np.mean(scores["oracle"])
        best = min((np.mean(v), k) for k, v in scores.items() if k not in ORACLES)
        print(f"{terrain}: {len(scores['cluster'])} splits ({seeds} seeds x {len(targets)} targets); the forward "
              f"models' contact scale per split (block width / tolerance): {', '.join(chosen)}")
        for name, v in scores.items():
            print(f"  {name:8s} MAE mean {np.mean(v):.4f}, range {min(v):.4f}-{max(v):.4f}, "
                  f"{np.mean(v) / oracle:.2f}x the oracle")
        print(f"  best non-oracle: {best[1]} {best[0]:.4f}, {best[0] / oracle:.2f}x the oracle")
        today = min((np.mean(v), k) for k, v in scores.items() if k in ("cluster", "knn", "physics", "hybrid"))
        goal_best, goal_fo = {"natural": (0.05, 0.04), "blocks": (0.035, 0.05)}[terrain]
        fo = np.mean(scores["forward_oracle"])
        print(f"  #26 goals: forward_oracle {fo:.4f} (goal <= {goal_fo}, {fo / oracle:.2f}x today's oracle); "
              f"best non-oracle {best[0]:.4f} (goal <= {goal_best}, {best[0] / today[0]:.2f}x today's best, "
              f"{today[1]} {today[0]:.4f})")
        for name, v in fitted.items():
            print(f"  {name} fits friction {np.mean(v):.3f} ({min(v):.3f}-{max(v):.3f}; simulated 0.8, "
                  "goal within 0.03)")
        goals_37(terrain, scores, calib)
        hindsight_blend({k: np.concatenate(v) for k, v in pooled.items()})
    return natural_parts, params


def hindsight_blend(pooled: dict[str, np.ndarray]) -> None:
    """The best mean of two non-oracle models (with their fallbacks), its weight chosen on the tested labels
    themselves: a bound on what any blend chosen by cross-validation on the training footholds can reach."""
    from analysis.choices import ORACLES

    mu = pooled.pop("mu")
    names = [n for n in pooled if n not in ORACLES]
    best = min((float(np.mean(np.abs(w * pooled[a] + (1 - w) * pooled[b] - mu))), a, b, float(w))
               for i, a in enumerate(names) for b in names[i + 1:] for w in np.linspace(0, 1, 21))
    oracle = float(np.mean(np.abs(pooled["forward_oracle"] - mu)))
    print(f"  the best blend in hindsight (weights chosen on the tested labels): {best[3]:.2f} {best[1]} + "
          f"{1 - best[3]:.2f} {best[2]}, MAE {best[0]:.4f} = {best[0] / oracle:.2f}x forward_oracle")


def goals_37(terrain: str, scores: dict[str, list[float]], calib: dict[str, dict[str, list]]) -> None:
    """The goals of predictions that generalise: against the forward oracle of the same splits; every tested
    foothold a value (with its fallback); the 90% intervals' coverage pooled over the splits."""
    from analysis.choices import ORACLES

    met = {True: "met", False: "MISSED"}
    fo = np.mean(scores["forward_oracle"])
    best = min((np.mean(calib[k]["all"]), k) for k in calib if k not in ORACLES)
    spread = np.ptp(scores["physics"]) if len(scores["physics"]) > 1 else 0.0
    gap = np.mean(calib["forward"]["all"]) - np.mean(calib["physics"]["all"])
    print(f"  goals: best non-oracle with its fallback {best[1]} {best[0]:.4f} = {best[0] / fo:.2f}x forward_oracle "
          f"(goal <= 1.25x: {met[best[0] <= 1.25 * fo]}"
          + (f"; blocks goal <= 0.035: {met[best[0] <= 0.035]}" if terrain == "blocks" else "") + ")")
    print(f"  forward - physics, every foothold: {gap:+.4f} (goal <= the split seeds' spread of physics, "
          f"{spread:.4f}: {met[gap <= spread]}); unpredicted after the fallback: 0 by construction, the models' own "
          + ", ".join(f"{k} {np.mean(v['unknown']):.1%}" for k, v in calib.items()))
    for name, c in calib.items():
        cov = float(np.mean(c["covered"]))
        print(f"  {name:14s} 90% interval covers {cov:.1%} of {len(c['covered'])} tested footholds (goal 87-93%: "
              f"{met[0.87 <= cov <= 0.93]}), median width {np.median(c['width']):.3f}")


def map_speed(parts: list, params: object, size_m: float) -> None:
    from analysis.choices import MODELS
    from analysis.dem import Dem, foot_surface
    from analysis.footholds import make_split
    from analysis.models import make_model
    from analysis.predict import map_footholds
    from analysis.predictors import fit_on, predict_on
    from contract.terrain import load_terrain

    terrain = load_terrain("natural", size_m=size_m, cell_size=1e-3, seed=3)
    hx, hy = terrain.half_extent
    dem = Dem(terrain.heights, 1e-3, (-hx, -hy), None, None, {})
    split = make_split(parts, None, 0, 0)
    t0 = time.perf_counter()
    foot = foot_surface(dem, params.foot_radius_m)
    t_foot = time.perf_counter() - t0
    t0 = time.perf_counter()
    cells = map_footholds(foot, foot, params.features, params)
    t_cells = time.perf_counter() - t0
    # the oracles' inputs, same cost
    cells.true_slope, cells.true_contacts, cells.friction = cells.slope, cells.contacts, np.full(len(cells), 0.8)
    print(f"map {dem.shape[1]}x{dem.shape[0]} = {dem.heights.size:.0e} cells: foot surface {t_foot:.2f} s, "
          f"features + contact slope {t_cells:.2f} s (the baseline)")
    for name in MODELS:
        model = fit_on(make_model(name, protocol=split.fit.protocol, period_s=split.fit.period_s), split.fit)
        t0 = time.perf_counter()
        mu = predict_on(model, cells)
        t = time.perf_counter() - t0
        print(f"  {name:8s} predict {t:.2f} s ({t / t_cells:.2f}x the features); end to end "
              f"{t_foot + t_cells + t:.2f} s; {np.isfinite(mu).mean():.1%} of the cells known")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="2 seeds and a 0.5 m map")
    ap.add_argument("--data", type=Path, default=ROOT / "logs" / "bench")
    ap.add_argument("--contact-scale", choices=("cv", "fixed", "both"), default="both",
                    help="the forward models' contacts on the DEM: chosen by cross-validation, the fixed 6 mm / 1 mm, "
                         "or both, the fixed first")
    ap.add_argument("--no-map", action="store_true", help="the accuracy only, not the 1e6-cell map's speed")
    args = ap.parse_args()
    logs = sessions(args.data)
    if args.contact_scale == "both":  # the fixed scale first: the baseline of the same run
        accuracy(logs, 2 if args.quick else 4, "fixed")
    parts, params = accuracy(logs, 2 if args.quick else 4, "cv" if args.contact_scale == "both" else args.contact_scale)
    if not args.no_map:
        map_speed(parts, params, 0.5 if args.quick else 1.0)


if __name__ == "__main__":
    main()
