"""Exploration benchmarks (issue #15): the learning curves of every strategy, and the time a choice takes
against the probe it precedes.

    .venv/bin/python bench/bench_explore.py [--terrains natural,blocks] [--model forward] [--seeds 0,1,2,3]
                                            [--budget 50] [--grid-budget 100] [--holdout 12] [--data logs/bench/explore]

Each terrain and seed runs `footprobe explore --compare` (the sessions go to `--data`, replaced each run; two
at a time); `--model` is the predictor refitted after each probe (default: explore's own default).

Goals:
- the best strategy reaches, within `--budget` probes (#37: within 25), the MAE the grid reaches with
  `--grid-budget` (against the ground-truth map, the forward oracle's since 2026-12-22, and on the held-out probed
  footholds), over the seeds; printed too: the probe from which each strategy stays within 1% of that MAE;
- #37: every strategy's curve against the ground-truth map ends below its first fit;
- the decision time per probe (the refit after the last label, and the choice) <= 5% of a probe's duration,
  measured in the same run: its rig time, and its wall time in lock-step simulation.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from analysis.candidates import ExploreParams
from footprobe.explore import settled_at

ROOT = Path(__file__).resolve().parents[1]


def run(terrain: str, seed: int, args: argparse.Namespace) -> dict:
    out = Path(args.data) / terrain / f"seed{seed}.mcap"
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "footprobe", "explore", "--compare", "--terrain", terrain, "--seed", str(seed),
           "--budget", str(args.budget), "--grid-budget", str(args.grid_budget), "--holdout", str(args.holdout),
           "-o", str(out), "--force", "--json"] + (["--model", args.model] if args.model else [])
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode:
        raise SystemExit(f"{terrain} seed {seed}: {proc.stderr.strip().splitlines()[-1]}")
    out.with_suffix(".json").write_text(proc.stdout)  # kept beside the logs: a summary that fails loses no run
    return json.loads(proc.stdout)


def at(curve: list[dict], n: int, key: str) -> float:
    values = [c[key] for c in curve if c["n"] <= n and c.get(key) is not None]
    return values[-1] if values else float("nan")


def summarise(results: dict[int, dict], budget: int) -> None:
    names = [s["name"] for s in next(iter(results.values()))["strategies"]]
    for key, what in (("mae", "against the ground-truth map (the forward oracle)"),
                      ("mae_holdout", "on the held-out probes")):
        if not any(c.get(key) is not None for r in results.values() for s in r["strategies"] for c in s["curve"]):
            continue  # --holdout 0: no held-out probes
        print(f"\nMAE {what}: mean (min-max) over seeds {sorted(results)}")
        print("  strategy     first fit             @10                   @25                   @50"
              "                   @last")
        for name in names:
            rows = [next(s for s in r["strategies"] if s["name"] == name)["curve"] for r in results.values()]
            first = np.array([next((c[key] for c in curve if c.get(key) is not None), np.nan) for curve in rows])
            cells = [f"{np.nanmean(first):.4f} ({np.nanmin(first):.4f}-{np.nanmax(first):.4f})"]
            for n in (10, 25, 50, 10_000):
                v = np.array([at(c, n, key) for c in rows])
                cells.append(f"{np.nanmean(v):.4f} ({np.nanmin(v):.4f}-{np.nanmax(v):.4f})")
            fitted = [[c[key] for c in curve if c.get(key) is not None] for curve in rows]
            lower = sum(f[-1] < f[0] for f in fitted if f)
            print(f"  {name:<12} " + "  ".join(cells) + f"  ends below its first fit on {lower} of {len(rows)} seeds")
        ref = "reference" if key == "mae" else "reference_holdout"
        for seed, r in results.items():
            if r.get(ref):
                reach = {k: v for k, v in r[ref]["probes_to_reach"].items()}
                at_budget = {s["name"]: at(s["curve"], budget, key) for s in r["strategies"] if s["name"] != "grid"}
                settle = {s["name"]: settled_at(s["curve"], key, 1.01 * r[ref]["grid_mae"]) for s in r["strategies"]}
                print(f"  seed {seed}: grid {r[ref]['grid_mae']:.4f} after {r[ref]['grid_probes']}; first reached at "
                      f"{reach}; within 1% for good from {settle}; at {budget}: "
                      + ", ".join(f"{k} {v:.4f}" for k, v in at_budget.items()))


def intervals(results: dict[int, dict]) -> None:
    """The 90% interval after the last refit (a model that cross-validates itself: auto) and the share of the true
    map it covers (#37: 87-93%)."""
    rows = {s["name"]: [next(x for x in r["strategies"] if x["name"] == s["name"])["curve"][-1]
                        for r in results.values()] for s in next(iter(results.values()))["strategies"]}
    if not any(c.get("interval") is not None for last in rows.values() for c in last):
        return
    print("\n90% interval after the last refit: half-width and the share of the true map it covers, mean (min-max)")
    for name, last in rows.items():
        half = np.array([c.get("interval") if c.get("interval") is not None else np.nan for c in last])
        cover = np.array([c.get("interval_covers") if c.get("interval_covers") is not None else np.nan for c in last])
        print(f"  {name:<12} +-{np.nanmean(half):.3f} ({np.nanmin(half):.3f}-{np.nanmax(half):.3f})  covers "
              f"{np.nanmean(cover):.1%} ({np.nanmin(cover):.1%}-{np.nanmax(cover):.1%})")


def timing(results: dict[int, dict]) -> None:
    print("\ndecision time per probe (mean, max) against the probe's duration, measured in the same sessions:")
    for name in [s["name"] for s in next(iter(results.values()))["strategies"]]:
        t = [next(s for s in r["strategies"] if s["name"] == name)["timing"] for r in results.values()]
        mean = np.mean([x["decision_mean_s"] for x in t])
        worst = max(x["decision_max_s"] for x in t)
        rig = np.mean([x["probe_rig_mean_s"] for x in t])
        wall = np.mean([x["probe_wall_mean_s"] for x in t])
        print(f"  {name:<12} {1e3 * mean:6.2f} ms (max {1e3 * worst:6.1f}): {100 * mean / rig:.2f}% of the probe's "
              f"{rig:.2f} s rig time, {100 * mean / wall:.2f}% of its {wall:.2f} s wall time in simulation "
              f"(max {100 * worst / rig:.1f}% / {100 * worst / wall:.1f}%; goal <= 5%)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--terrains", default="natural,blocks")
    p.add_argument("--model", default=None, help="the explore model (default: footprobe explore's default)")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--budget", type=int, default=50)
    p.add_argument("--grid-budget", type=int, default=100)
    p.add_argument("--holdout", type=int, default=12)
    p.add_argument("--data", default=str(ROOT / "logs" / "bench" / "explore"))
    p.add_argument("--quick", action="store_true", help="one seed, budget 12, grid 16, holdout 4")
    args = p.parse_args()
    if args.quick:
        args.seeds, args.budget, args.grid_budget, args.holdout = "0", 12, 16, 4
    seeds = [int(s) for s in args.seeds.split(",")]
    jobs = [(terrain, seed) for terrain in args.terrains.split(",") for seed in seeds]
    with ThreadPoolExecutor(2) as pool:  # each session is one process; two share the machine's cores
        done = dict(zip(jobs, pool.map(lambda job: run(*job, args), jobs), strict=True))
    for terrain in args.terrains.split(","):
        results = {seed: done[terrain, seed] for seed in seeds}
        print(f"\n== {terrain}, model {args.model or ExploreParams().model}")
        summarise(results, args.budget)
        intervals(results)
        timing(results)


if __name__ == "__main__":
    main()
