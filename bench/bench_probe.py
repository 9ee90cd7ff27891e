"""Probe-session benchmarks: wall time per probe and the session's real-time factor in lock-step, and
control-loop timing in real-time mode (the twin in its own process).

    .venv/bin/python bench/bench_probe.py [--quick]

Goal (issue #5): a 10 x 10 grid session on `blocks` in under 2 minutes on this machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from rig.config import RigConfig, SimConfig
from rig.experiment import parse_footholds, probe_session
from rig.session import twin_process


def lockstep(grid: str, tmp: Path) -> None:
    cfg = RigConfig(sim=SimConfig(terrain="blocks", friction=0.8))
    footholds = parse_footholds(grid)
    s, _ = probe_session(cfg, footholds, tmp / "bench.mcap", scan_frames=5, progress=False, force=True)
    per_probe = s["wall_time_s"] / max(1, s["probes"])
    projected = per_probe * 100
    print(f"lock-step {grid} on blocks: {s['probes']} probes in {s['wall_time_s']:.1f} s ({per_probe:.2f} s wall and "
          f"{s['sim_time_s'] / max(1, s['probes']):.2f} s simulated per probe, real-time factor "
          f"{s['realtime_factor']:.2f}); outcomes {s['outcomes']}; a 10x10 session would take {projected / 60:.1f} min "
          f"(goal < 2 min)")


def realtime(tmp: Path) -> None:
    import rig.session as session

    with twin_process(tmp, duration_s=300, drives={"watchdog_s": 0.2}) as toml:
        clocks = []
        original = session.WallClock

        def recording_clock() -> object:
            clocks.append(original())
            return clocks[-1]

        session.WallClock = recording_clock  # type: ignore[misc]
        start = time.monotonic()
        try:
            s, _ = probe_session(RigConfig.load(toml), parse_footholds("grid:1x1"), tmp / "rt.mcap", scan_frames=0,
                                 realtime=True, progress=False, force=True)
        finally:
            session.WallClock = original  # type: ignore[misc]
        elapsed = time.monotonic() - start
    late = np.asarray(clocks[0].lateness)
    print(f"real-time probe (logging on): {len(late) / elapsed:.0f} ticks/s for 1000 wanted, late > 1 ms "
          f"{100 * np.mean(late > 1e-3):.1f}%, p99 lateness {np.percentile(late, 99) * 1e3:.2f} ms; "
          f"outcome {s['outcomes']}, mu_F {s['mu_f']['median']}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    q = parser.parse_args().quick
    with tempfile.TemporaryDirectory() as d:
        lockstep("grid:2x2" if q else "grid:4x4", Path(d))
        realtime(Path(d))


if __name__ == "__main__":
    main()
