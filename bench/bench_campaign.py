"""Campaigns on Dask: throughput with 1 and 2 workers, scheduler overhead, and a killed worker.

    .venv/bin/python bench/bench_campaign.py [--quick]

Ratios are against a baseline measured in the same run (1 worker; the sum of the sessions' own times).
"""

from __future__ import annotations

import argparse
import os
import signal
import tempfile
import threading
import time
from pathlib import Path

from footprobe.campaign import CampaignConfig, read_manifest, run_campaign


def small(n: int) -> CampaignConfig:
    return CampaignConfig(terrains=["flat"], frictions=[0.8], seeds=list(range(n)), footholds=["grid:1x1"],
                          scan_frames=1)


def throughput(tmp: Path, n: int) -> None:
    rates = {}
    for workers in (1, 2):
        start = time.perf_counter()
        result = run_campaign(small(n), tmp / f"w{workers}", workers=workers, progress=False)
        assert result.done == n, result
        rates[workers] = n / (time.perf_counter() - start) * 60
    print(f"throughput, {n} small sim sessions (grid:1x1): 1 worker {rates[1]:.1f} sessions/min, 2 workers "
          f"{rates[2]:.1f} sessions/min -> {rates[2] / rates[1]:.2f}x (goal >= 1.8x on 2 cores)")


def overhead(tmp: Path, n: int, footholds: str) -> None:
    campaign = CampaignConfig(terrains=["flat"], frictions=[0.8], seeds=list(range(n)), footholds=[footholds],
                              scan_frames=1)
    start = time.perf_counter()
    run_campaign(campaign, tmp / "long", workers=2, progress=False)
    wall = time.perf_counter() - start
    rows = read_manifest(tmp / "long")
    busy = sum(r["wall_time_s"] for r in rows) / 2
    print(f"scheduler overhead, {n} sessions of {min(r['wall_time_s'] for r in rows):.1f}-"
          f"{max(r['wall_time_s'] for r in rows):.1f} s on 2 workers: wall {wall:.1f} s against {busy:.1f} s of "
          f"sessions per worker -> {wall / busy:.3f}x (goal <= 1.05x; includes starting the cluster)")


def killed_worker(tmp: Path, n: int) -> None:
    """SIGKILL one worker process mid-campaign: Dask reruns its task elsewhere, the nanny restarts the worker."""
    killed: list[int] = []

    def kill_one(client: object) -> None:
        def later() -> None:
            time.sleep(4.0)
            pids = list(client.run(os.getpid).values())  # type: ignore[attr-defined]
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

        threading.Thread(target=later, daemon=True).start()

    result = run_campaign(small(n), tmp / "killed", workers=2, progress=False, on_client=kill_one)
    if result.failed:  # a worker lost twice in a row gives up the task: the resume reruns it
        result = run_campaign(small(n), tmp / "killed", workers=2, progress=False, retry_failed=True)
    statuses = [r["status"] for r in read_manifest(tmp / "killed")]
    print(f"killed worker (pid {killed[0] if killed else '-'}): {statuses.count('done')}/{n} sessions done "
          f"after the campaign{' and a resume' if result.skipped else ''}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        throughput(tmp, 4 if args.quick else 8)
        overhead(tmp, 2 if args.quick else 4, "grid:2x2" if args.quick else "grid:3x3")
        killed_worker(tmp, 4 if args.quick else 6)


if __name__ == "__main__":
    main()
