"""Rig-layer benchmarks: the real-time factor of a probe session in each simulated mode against the raw MuJoCo
step rate of the same model (the limit), and real-time mode timing at a 1 kHz control rate.

    .venv/bin/python bench/bench_rig.py [--quick]

Goals (each printed beside its number): the blocks 3x3 session (`footprobe probe --terrain blocks --footholds
grid:3x3`, full logging) at >= 10x real time in sim mode, >= 0.07 of the raw mj_step rate measured around it
(three runs, each between two measurements of the limit, the median printed: the host's speed cancels), and >= 3x
in twin mode, whose tick costs no more than the sim tick plus python-can's bus for the frames a tick sends
(measured here too); a live view keeps >= 0.9 of that; 1 kHz real-time control against a twin process with
logging on at p99 lateness <= 0.3 ms over 60 s, the rig's CPU time per tick <= 150 µs median. Where the simulated
tick's time goes, part by part: bench/bench_tick.py.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from logformat.header import RecorderConfig
from logformat.writer import Recorder
from rig.clock import WallClock, freeze_heap
from rig.config import RigConfig
from rig.control import FootController
from rig.experiment import parse_footholds, probe_session
from rig.registry import make_devices
from rig.rig import Rig
from rig.session import apply_overrides, open_rig, twin_process
from rig.sim.world import mujoco  # `make bench` exports MUJOCO_GL=egl before MuJoCo is first imported


def probe_motion(rig: Rig, ticks: int) -> None:
    """Press 25 N and push a rotating tangential force: the load pattern of a probe."""
    ctl = FootController(rig.kinematics)
    obs = rig.tick()
    target = rig.kinematics.foot_position(obs.q)
    target[2] = 0.02
    for k in range(ticks):
        phi = 2 * np.pi * 0.5 * k * rig.period
        ft = 5.0 * min(1.0, k / 500)
        force = np.array([ft * np.cos(phi), ft * np.sin(phi), -25.0 * min(1.0, k / 300)])
        c = rig.contact_force(obs)
        rig.drives.set_torques(ctl.torques(obs.q, obs.qd, target, force, (True, True, True),
                                           None if c is None else -c))
        obs = rig.tick()


def mj_step_limit(cfg: RigConfig, seconds: float) -> float:
    """Raw mj_step rate on the session's model with the foot pressed into the terrain: the ceiling."""
    with open_rig(cfg.model_copy(update={"depth": cfg.depth.model_copy(update={"kind": "none"})})) as (rig, bench):
        rig.enable()
        probe_motion(rig, 400)
        m, d = bench.sim.model, bench.sim.data
        snapshot = mujoco.MjData(m)
        mujoco.mj_copyData(snapshot, m, d)
        n = int(seconds / bench.sim.timestep)
        start = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(m, snapshot)
        return n * bench.sim.timestep / (time.perf_counter() - start)


def bus_cost_us(frames: int, n: int = 2000) -> float:
    """µs that python-can's virtual bus costs to send and receive `frames` frames: what a twin tick adds."""
    import can

    channel = f"bench-{time.monotonic_ns()}"
    with can.Bus(interface="virtual", channel=channel) as tx, can.Bus(interface="virtual", channel=channel) as rx:
        msg = can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False)
        start = time.perf_counter()
        for _ in range(n):
            for _ in range(frames):
                tx.send(msg)
            while rx.recv(0.0) is not None:
                pass
        return 1e6 * (time.perf_counter() - start) / n


def udp_cost_us(sizes: dict[int, float], n: int = 2000) -> float:
    """µs that loopback UDP costs to send and receive what a twin tick streams: {datagram bytes: datagrams a tick}
    (the F/T's RDT records, the tracker's NatNet frames), sendto() on one socket and recv() on another."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        address = rx.getsockname()
        total = 0.0
        for size, per_tick in sizes.items():
            data = bytes(size)
            start = time.perf_counter()
            for _ in range(n):
                tx.sendto(data, address)
                rx.recv(65536)
            total += per_tick * 1e6 * (time.perf_counter() - start) / n
        return total


TWIN_FRAMES_PER_TICK = 13  # 6 RPDOs and a SYNC from the master, 6 TPDOs back (heartbeats aside)


def twin_datagrams(cfg: RigConfig) -> dict[int, float]:
    """What a twin tick streams over UDP: an RDT record per F/T sample, a NatNet frame per tracker frame (their
    encoders' sizes), per control tick."""
    from contract.leg import MARKERS
    from rig.forcetorque.rdt import RdtRecord, encode_record
    from rig.tracker.base import LabeledMarker, MocapFrame
    from rig.tracker.natnet import encode_frame, parse_version

    period = cfg.drives.sync_period_s
    frame = MocapFrame(1, 0.0, tuple(LabeledMarker(i, (0.0, 0.0, 0.0), False) for i in range(len(MARKERS))))
    return {len(encode_record(RdtRecord(1, 1, 0, (0,) * 6))): cfg.forcetorque.rate_hz * period,
            len(encode_frame(frame, parse_version(cfg.tracker.natnet_version))): cfg.tracker.rate_hz * period}


def sessions(tmp: Path, grid: str, repeats: int = 3) -> None:
    """The sim session `repeats` times, each between two measurements of the raw mj_step rate (this host's speed
    swings by up to 1.8x within minutes: a ratio holds only against the limit measured around it); the median
    pair is the one printed against the goals. Then the twin session once, against the last limit."""
    base = apply_overrides(RigConfig.load("virtual"), terrain="blocks")
    pairs = []
    for _ in range(repeats):
        before = mj_step_limit(base, 1.0)
        summary, wall = _session(base.with_mode("sim"), grid, tmp / f"sim{len(pairs)}.mcap")
        limit = 0.5 * (before + mj_step_limit(base, 1.0))
        pairs.append((summary["realtime_factor"] / limit, limit, summary, wall))
        print(f"  sim run {len(pairs)}: {summary['realtime_factor']:.2f}x real time against mj_step {limit:.1f}x "
              f"around it: {pairs[-1][0]:.3f} of the limit")
    _, limit, summary, wall = sorted(pairs, key=lambda p: p[0])[len(pairs) // 2]
    print(f"raw mj_step on the bench model (blocks, foot in contact): {limit:.1f}x real time (the limit, around the "
          "median run)")
    tick_us = {"sim": _report("sim", 10.0, base.with_mode("sim"), grid, summary, wall, limit)}
    twin = base.with_mode("twin")
    summary, wall = _session(twin, grid, tmp / "twin.mcap")
    tick_us["twin"] = _report("twin", 3.0, twin, grid, summary, wall, limit)
    bus = bus_cost_us(TWIN_FRAMES_PER_TICK)
    udp = udp_cost_us(twin_datagrams(twin))
    print(f"twin tick {tick_us['twin']:.0f} µs against the sim tick plus python-can's bus for its "
          f"{TWIN_FRAMES_PER_TICK} frames, {tick_us['sim']:.0f} + {bus:.0f} = {tick_us['sim'] + bus:.0f} µs "
          f"(goal: <=); loopback UDP for its F/T and tracker datagrams (not in the goal) {udp:.0f} µs more: "
          f"{tick_us['sim'] + bus + udp:.0f} µs")


def _session(cfg: RigConfig, grid: str, path: Path) -> tuple[dict, float]:
    start = time.perf_counter()
    summary, _ = probe_session(cfg, parse_footholds(grid), path, progress=False)
    return summary, time.perf_counter() - start


def _report(mode: str, goal: float, cfg: RigConfig, grid: str, summary: dict, wall: float, limit: float) -> float:
    """The session's line against its goals; its µs per tick."""
    rtf = summary["realtime_factor"]
    share = "goal >= 0.07" if mode == "sim" else "no goal"
    tick_us = 1e6 * cfg.drives.sync_period_s / rtf
    print(f"{mode:>4} mode, blocks {grid}, full logging: {rtf:.2f}x real time (goal >= {goal:g}x), "
          f"{rtf / limit:.3f} of the mj_step limit ({share}); {summary['sim_time_s']:.1f} s simulated in "
          f"{wall:.1f} s, mu_F median {summary['mu_f']['median']:.3f}; {tick_us:.0f} µs per tick")
    return tick_us


_CLIENT = """
import asyncio, json, sys, time
import websockets

async def run(port: int) -> None:
    count, deadline = 0, time.monotonic() + 600
    while time.monotonic() < deadline:
        try:
            url = f"ws://127.0.0.1:{port}"
            async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
                async for raw in ws:
                    if isinstance(raw, str):
                        msg = json.loads(raw)
                        if msg["op"] == "advertise":
                            subs = [{"id": c["id"], "channelId": c["id"]} for c in msg["channels"]]
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    else:
                        count += 1
                print(count, flush=True)
                return
        except (OSError, websockets.WebSocketException):
            await asyncio.sleep(0.05)

asyncio.run(run(int(sys.argv[1])))
"""


def live_overhead(tmp: Path, grid: str) -> None:
    """The same sim session without a live view, with Foxglove's server and a client subscribed to every
    channel, and with the rerun live view (its viewer serving the web viewer). Goal: >= 0.9x the factor."""
    from rig.live import LiveConfig

    cfg = apply_overrides(RigConfig.load("virtual"), terrain="blocks")
    footholds = parse_footholds(grid)
    base, _ = probe_session(cfg, footholds, tmp / "nolive.mcap", progress=False)
    port = 18765
    # the client is its own process, as the Foxglove app is: it decodes nothing, it only counts frames
    client = subprocess.Popen([sys.executable, "-c", _CLIENT, str(port)], stdout=subprocess.PIPE, text=True)
    fox, _ = probe_session(cfg, footholds, tmp / "fox.mcap", progress=False, live=LiveConfig(port=port))
    out, _ = client.communicate(timeout=60)
    counts = [int(out.strip() or 0)]
    rer, _ = probe_session(cfg, footholds, tmp / "rerun.mcap", progress=False,
                           live=LiveConfig(kind="rerun", port=19090, grpc_port=19876))
    b = base["realtime_factor"]
    print(f"live view, sim blocks {grid}: without {b:.2f}x; --live foxglove with a client on every channel "
          f"{fox['realtime_factor']:.2f}x ({fox['realtime_factor'] / b:.2f} of it, {counts[0]:,} messages "
          f"streamed); --live rerun {rer['realtime_factor']:.2f}x ({rer['realtime_factor'] / b:.2f}) (goal >= 0.9)")


def realtime(seconds: float, tmp: Path, logging: str = "threaded", compression: str = "zstd",
             by_part: bool = False) -> None:
    """1 kHz on the wall clock against a twin process; `logging`: off, threaded (the writer thread builds and
    writes while the loop sleeps) or inline (the loop writes its own messages). `by_part`: also the CPU of each
    device call (their timers add a few µs a tick to the total)."""
    with twin_process(tmp, duration_s=seconds + 60) as toml:
        cfg = RigConfig.load(toml)
        cfg.depth.kind = "none"
        clock = WallClock()
        rig = Rig(cfg, clock, make_devices(cfg))
        rig.connect(10.0)
        # as open_rig does on the wall clock, before the drives are enabled: a full collection of the numba-sized
        # heap takes ~0.1 s, and an enabled drive that misses its RPDOs for 50 ms faults (it did here, until
        # 2026-12-25: the runs before measured a rig whose drives had faulted at the start)
        freeze_heap()
        rig.enable(2.0)
        for _ in range(20):  # the clock settles before it is measured
            rig.tick()
        clock.lateness.clear()
        cpu: list[float] = []  # the loop's CPU time per period (thread time: the sleep excluded, the slack's work not)
        advance = clock.advance

        def timed_advance(dt: float, idle: object = None) -> None:
            cpu.append(time.thread_time())
            advance(dt, idle)  # type: ignore[arg-type]  # Rig passes a Recorder.idle or None

        clock.advance = timed_advance  # type: ignore[method-assign]  # measured, not changed
        parts = cpu_parts(rig) if by_part else {}
        start = time.monotonic()
        if logging != "off":
            config = RecorderConfig(threaded=logging == "threaded", compression=compression)
            with Recorder(tmp / "rt.mcap", config, handle_sigterm=False, force=True) as rec:  # its own scratch file
                rig.recorder = rec
                probe_motion(rig, int(seconds / rig.period))
                rig.recorder = None
        else:
            probe_motion(rig, int(seconds / rig.period))
        if rig.drives.faulted() or not rig.drives.all_enabled():
            raise RuntimeError(f"the drives did not stay enabled through the run (faulted: {rig.drives.faulted()}, "
                               f"EMCY {rig.drives.emcy}): its numbers would be a stopped rig's")
        late = np.asarray(clock.lateness)
        paced = len(late) * rig.period / max(time.monotonic() - start, 1e-9)
        rig.close()
    state = "off" if logging == "off" else f"on ({logging}, {compression})"
    per_tick = np.diff(cpu) * 1e6
    print(f"real-time 1 kHz control, twin in its own process, logging {state}: {len(late)} ticks, late > 0.5 ms "
          f"{100 * np.mean(late > 5e-4):.2f}%, late > 1 ms {100 * np.mean(late > 1e-3):.2f}%, p99 lateness "
          f"{np.percentile(late, 99) * 1e3:.3f} ms (goal <= 0.3 ms with logging), max {late.max() * 1e3:.2f} ms; "
          f"paced at {paced:.3f}x real time (goal: <= 1); the rig's CPU time per tick median "
          f"{np.median(per_tick):.0f} µs, p99 {np.percentile(per_tick, 99):.0f} µs (goal: median <= 150 µs)")
    ticks = max(1, len(late))
    if parts:
        print("  the rig's CPU per tick, mean µs, by part (each call timed, its timer's cost included): "
              + ", ".join(f"{name} {1e6 * seconds / ticks:.1f}" for name, seconds in parts.items()))


def cpu_parts(rig: Rig) -> dict[str, float]:
    """Each device call of the tick wrapped in thread-time counters (the sleep is the clock's wait, the logging
    what the recorder does on the loop's thread): {part: CPU seconds}, filled as the rig ticks."""
    parts: dict[str, float] = {}

    def timed(owner: object, name: str, part: str) -> None:
        fn = getattr(owner, name)
        parts.setdefault(part, 0.0)

        def wrapper(*args: object, **kwargs: object) -> object:
            t0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                parts[part] += time.thread_time() - t0

        setattr(owner, name, wrapper)

    for owner, name, part in ((rig.drives, "send_commands", "CAN send (RPDOs, SYNC)"),
                              (rig.drives, "receive", "CAN receive (TPDOs, heartbeats)"),
                              (rig.ft, "receive", "F/T (RDT datagrams)"),
                              (rig.tracker, "receive", "tracker (NatNet frames)"),
                              (rig, "_log_commands", "logging"), (rig, "_log_tick", "logging"),
                              (rig.clock, "advance", "the clock's wait (the sleep's system calls, idle logging)")):
        timed(owner, name, part)
    return parts


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    q = parser.parse_args().quick
    with tempfile.TemporaryDirectory() as d:
        sessions(Path(d), "grid:2x2" if q else "grid:3x3", 1 if q else 3)
        live_overhead(Path(d), "grid:2x2")
        for logging, compression in (("off", "zstd"), ("inline", "lz4"), ("inline", "zstd"), ("threaded", "lz4")):
            realtime(3.0 if q else 60.0, Path(d), logging, compression)  # inline lz4: what sessions use
        realtime(3.0 if q else 20.0, Path(d), "inline", "lz4", by_part=True)  # where the rig's CPU goes


if __name__ == "__main__":
    main()
