"""Where a simulated tick goes: µs per 1 ms control tick, by part, in a sim-mode probe session (blocks, full
logging), instrumented.

    .venv/bin/python bench/bench_tick.py [--grid grid:2x2] [--against REF]

`--against REF` runs the same measurement on git REF first (a temporary worktree, its own modules) and prints
the two side by side: the parts before and after a change, on the same host in the same run.

Every function of the per-tick path is wrapped by a timer that charges its own time (its callees' excluded) to
a part; the wrappers' own cost, measured on an empty function in the same run, is taken off each part per
call. The same session runs once uninstrumented first: its µs per tick is the total the parts should add up to
(the instrumented total is printed beside it, as the check of the method).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

from rig.config import RigConfig
from rig.experiment import parse_footholds, probe_session
from rig.session import apply_overrides
from rig.sim.world import mujoco  # noqa: F401  # `make bench` exports MUJOCO_GL=egl before MuJoCo is first imported

# (module, qualified name, part): the per-tick path, each function charged to one part
PARTS: list[tuple[str, str, str]] = [
    ("rig.sim.world", "Simulation.step", "MuJoCo step"),
    ("rig.sim.world", "Simulation._place_contact_planes", "contact planes"),
    ("rig.sim.world", "Simulation.joint_positions", "bench step"),
    ("rig.sim.world", "Simulation.joint_velocities", "bench step"),
    ("rig.sim.bench", "SimBench.step", "bench step"),
    ("rig.sim.bench", "SimBench._substep", "bench step"),
    ("rig.sim.bench", "SimBench._exchange", "drive model"),
    ("rig.sim.bench", "SimBench._emit_sensors", "sensors"),
    ("rig.sim.bench", "SimBench._emit_wrench", "sensors"),
    ("rig.sim.bench", "SimBench._emit_markers", "sensors"),
    ("rig.sim.gauge", "GaugeModel.sample", "sensors"),
    ("rig.sim.markers", "MarkerModel.frame_of", "sensors"),
    ("rig.clock", "LockstepClock.advance", "bench step"),
    ("rig.sim.devices", "SimDrives.send_commands", "drive model"),
    ("rig.sim.devices", "SimDrives.receive", "drive model"),
    ("rig.sim.canopen", "EmulatedDrive.compute_torque", "drive model"),
    ("rig.sim.motor", "DriveBank.torques", "drive model"),
    ("rig.sim.motor", "DriveBank.sync", "drive model"),
    ("rig.sim.motor", "DriveBank.watchdog_expired", "drive model"),
    ("rig.sim.canopen", "EmulatedDrive.tpdo_values", "drive model"),
    ("rig.sim.canopen", "EmulatedDrive.latch", "drive model"),
    ("rig.drives.base", "Drives.set_torques", "drive model"),
    ("rig.drives.base", "Drives.set_positions", "drive model"),
    ("rig.drives.base", "Drives.positions", "rig tick"),
    ("rig.drives.base", "Drives.velocities", "rig tick"),
    ("rig.drives.base", "Drives.torques", "rig tick"),
    ("rig.rig", "Rig.tick", "rig tick"),
    ("rig.sim.devices", "SimForceTorque.receive", "rig tick"),
    ("rig.sim.devices", "SimTracker.receive", "rig tick"),
    ("rig.rig", "foot_pose_from_markers", "rig tick"),
    ("rig.control", "FootController.torques", "controller"),
    ("rig.kinematics", "LegKinematics.foot_position", "controller"),
    ("rig.rig", "Rig.contact_force", "contact force"),
    ("rig.probe", "Prober._contact", "contact force"),
    ("rig.probe", "Prober._sense", "contact force"),  # the kinematics, the contact force and the bounds, compiled
    ("rig.probe", "force_command", "controller"),  # the force-controlled phases' law, compiled
    ("rig.probe", "Prober._safety", "safety"),
    ("rig.probe", "Prober._force_tick", "slip and ramp maths"),
    ("rig.probe", "Prober._tick", "slip and ramp maths"),
    ("rig.probe", "Prober._slipped", "slip and ramp maths"),
    ("rig.probe", "Prober._tangential_ramp", "slip and ramp maths"),
    ("rig.probe", "Prober._normal_ramp", "slip and ramp maths"),
    ("rig.rig", "Rig._log_tick", "logging"),
    ("rig.rig", "Rig._log_commands", "logging"),
    ("logformat.writer", "Recorder.write", "logging"),
    ("logformat.writer", "Recorder.write_deferred", "logging"),
    ("logformat.rows", "Rows.append", "logging"),
    ("logformat.writer", "Recorder.hand_over", "logging"),
    ("rig.probe", "Prober._log_force_command", "logging"),
]
ORDER = ["MuJoCo step", "contact planes", "drive model", "sensors", "bench step", "rig tick", "controller",
         "contact force", "safety", "slip and ramp maths", "logging"]


class Timers:
    def __init__(self) -> None:
        self.own: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[list] = []  # [part, start, children's time]

    def wrap(self, fn: Callable, part: str, name: str = "") -> Callable:
        """`fn` charging its own time to `part` and to `name` (the function's row of --functions)."""
        stack, own, calls, clock = self._stack, self.own, self.calls, time.perf_counter
        key = f"{part} / {name}" if name else ""

        @functools.wraps(fn)
        def timed(*args: object, **kwargs: object) -> object:
            frame = [part, clock(), 0.0]
            stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                stack.pop()
                spent = clock() - frame[1]
                own[part] += spent - frame[2]
                calls[part] += 1
                if key:
                    own[key] += spent - frame[2]
                    calls[key] += 1
                if stack:
                    stack[-1][2] += spent
        return timed


def _resolve(module: str, qualname: str) -> tuple[object, str]:
    owner: object = sys.modules[module] if module in sys.modules else __import__(module, fromlist=["_"])
    *path, name = qualname.split(".")
    for attr in path:
        owner = getattr(owner, attr)
    return owner, name


def wrapper_cost(timers: Timers, n: int = 200_000) -> float:
    """Seconds a wrapper adds per call (measured on an empty function, charged to nothing we report)."""
    def empty() -> None:
        return None
    timed = timers.wrap(empty, "_calibration")
    start = time.perf_counter()
    for _ in range(n):
        empty()
    bare = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(n):
        timed()
    return (time.perf_counter() - start - bare) / n


def session(cfg: RigConfig, grid: str, out: Path) -> dict:
    out.unlink(missing_ok=True)
    summary, _ = probe_session(cfg, parse_footholds(grid), out, progress=False)
    return summary


def measure(grid: str) -> dict:
    cfg = apply_overrides(RigConfig.load("virtual"), terrain="blocks").with_mode("sim")
    with tempfile.TemporaryDirectory() as d:
        plain = session(cfg, grid, Path(d) / "plain.mcap")
        timers = Timers()
        per_call = wrapper_cost(timers)
        originals = []
        for module, qualname, part in PARTS:
            try:
                owner, name = _resolve(module, qualname)
                fn = getattr(owner, name)
            except (ImportError, AttributeError):  # a part of another version of the tick (--against)
                continue
            originals.append((owner, name, fn))
            setattr(owner, name, timers.wrap(getattr(owner, name), part, f"{module}.{qualname}"))
        try:
            timed = session(cfg, grid, Path(d) / "timed.mcap")
        finally:
            for owner, name, fn in originals:
                setattr(owner, name, fn)
    ticks = round(timed["sim_time_s"] / cfg.drives.sync_period_s)
    us = {p: 1e6 * (timers.own[p] - per_call * timers.calls[p]) / ticks for p in ORDER}
    wall_tick = 1e6 * plain["wall_time_s"] / ticks
    us["the rest (setup, scan, session loop, untimed calls)"] = wall_tick - sum(us.values())
    us["total"] = wall_tick
    functions = {k: 1e6 * (timers.own[k] - per_call * timers.calls[k]) / ticks for k in timers.own if " / " in k}
    return {"ticks": ticks, "realtime_factor": plain["realtime_factor"], "wrapper_ns": 1e9 * per_call, "us": us,
            "functions": functions, "calls": {k: timers.calls[k] / ticks for k in functions}}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--grid", default="grid:2x2")
    parser.add_argument("--against", metavar="REF", help="also run this bench on git REF (a worktree), first")
    parser.add_argument("--functions", action="store_true", help="also each timed function's own µs per tick")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # how --against reads a run
    args = parser.parse_args()
    before = against(args.against, args.grid) if args.against else None
    now = measure(args.grid)
    if args.json:
        print(json.dumps(now))
        return
    runs = ([(args.against, before)] if before else []) + [("this tree", now)]
    print(f"sim mode, blocks {args.grid}, full logging, {now['ticks']} ticks; the wrapper's cost per call taken off; "
          "each total is the uninstrumented session's µs per tick (setup and scan included)")
    print("| part | " + " | ".join(f"{name}: µs per tick" for name, _ in runs) + " |")
    print("| --- |" + " --- |" * len(runs))
    for part in now["us"]:
        print(f"| {part} | " + " | ".join(f"{run['us'][part]:.1f}" for _, run in runs) + " |")
    print("| real-time factor | " + " | ".join(f"{run['realtime_factor']:.2f}x" for _, run in runs) + " |")
    if args.functions:
        print("\n| this tree: part / function | µs per tick (own) | calls per tick |\n| --- | --- | --- |")
        for key, us in sorted(now["functions"].items(), key=lambda kv: -kv[1]):
            print(f"| {key} | {us:.1f} | {now['calls'][key]:.2f} |")


def against(ref: str, grid: str) -> dict:
    """This file run in a worktree of `ref` (its own modules; parts it lacks are skipped)."""
    root = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as d:
        tree = Path(d) / "tree"
        subprocess.run(["git", "-C", str(root), "worktree", "add", "-q", "--detach", str(tree), ref], check=True)
        try:
            env = {**os.environ, "PYTHONPATH": str(tree)}
            subprocess.run([sys.executable, "-m", "rig.kernels"], cwd=tree, env=env, check=True)  # numba's cache
            out = subprocess.run([sys.executable, __file__, "--grid", grid, "--json"], cwd=tree, env=env,
                                 check=True, capture_output=True, text=True).stdout
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], check=True)
    return json.loads(out.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
