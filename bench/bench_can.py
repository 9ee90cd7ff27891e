"""The twin's CAN exchange outside a session: what its drives' emulation and the rig's CANopen master cost per
control tick, on recorded traffic.

    .venv/bin/python bench/bench_can.py [--against REF] [--repeats N]

- the network: `tests/data/drive_network_recorded.npz` (a lock-step twin session's traffic, `blocks` grid:1x2)
  replayed through `rig.sim.canbus.DriveNetwork` on python-can's virtual bus, µs per poll over its cyclic part
  (polls 1000-3899: the RPDOs and SYNC of one tick each, the drives' answers);
- the master's receive: `DriveChain.receive` draining one tick's six TPDOs (three drives, TPDO1 and TPDO2);
- the master's send: `DriveChain.send_commands`, one tick's RPDOs and SYNC, torque mode.

`--against REF` runs the same measurements on git REF (a worktree, its own modules) alternated with this tree's,
`--repeats` times each (default 3), and prints the medians side by side with their ratio: the host's speed, which
swings within minutes here, cancels in the ratio. The recorded traffic is this tree's file in both.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import can
import numpy as np

RECORDED = Path(__file__).resolve().parent.parent / "tests" / "data" / "drive_network_recorded.npz"
CYCLIC = range(1000, 3900)  # the recording's polls between the enable and the injected fault


def network_us(path: Path) -> float:
    """µs per `DriveNetwork.poll` over the recording's cyclic polls (the frames sent before each, not timed)."""
    from rig.drives.config import DrivesConfig
    from rig.drives.master import FastVirtualBus
    from rig.sim.canbus import DriveNetwork

    with np.load(path) as npz:
        data = {name: npz[name] for name in npz.files}
    polls = data["polls"]
    ins = np.searchsorted(data["in_poll"], np.arange(len(polls) + 1))
    frames = [[can.Message(arbitration_id=int(data["in_id"][j]), data=bytes(data["in_data"][j][:data["in_dlc"][j]]),
                           is_extended_id=False) for j in range(ins[k], ins[k + 1])] for k in range(len(polls))]
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    master, bus = FastVirtualBus(channel=channel), FastVirtualBus(channel=channel)
    net = DriveNetwork(bus, DrivesConfig())
    total = 0.0
    try:
        for k in range(CYCLIC.stop):
            row = polls[k]
            for msg in frames[k]:  # a fresh Message a frame, as a sender makes them
                master.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=False))
            start = time.perf_counter()
            net.poll(float(row[0]), row[1:4], row[4:7])
            if k in CYCLIC:
                total += time.perf_counter() - start
            for _ in range(int(row[8])):
                net._bank.torques(row[1:4], row[4:7])
            while master.recv(0.0) is not None:
                pass
    finally:
        master.shutdown()
        bus.shutdown()
    return 1e6 * total / len(CYCLIC)


def master_us(n: int = 20000) -> tuple[float, float]:
    """µs per `DriveChain.receive` of a tick's six TPDOs, and per `send_commands` (torque mode)."""
    from rig.drives import canopen as co
    from rig.drives.config import DrivesConfig
    from rig.drives.master import DriveChain, FastVirtualBus

    channel = f"bench-{uuid.uuid4().hex[:8]}"
    drives, chain_bus = FastVirtualBus(channel=channel), FastVirtualBus(channel=channel)
    chain = DriveChain(DrivesConfig(), bus=chain_bus)
    chain.connect()
    chain.command_words[1] = int(co.Mode.CST)
    tpdo1, tpdo2 = bytes([0x37, 0x06, 0x0A, 0, 0x10, 0, 0xF0, 0xFF]), bytes([1, 2, 3, 0xF4, 5, 6, 7, 0x88])
    received = sent = 0.0
    try:
        for k in range(n):
            for node in (1, 2, 3):
                drives.send(can.Message(arbitration_id=0x180 + node, data=tpdo1, is_extended_id=False))
                drives.send(can.Message(arbitration_id=0x280 + node, data=tpdo2, is_extended_id=False))
            start = time.perf_counter()
            chain.receive(k)
            middle = time.perf_counter()
            chain.send_commands()
            received, sent = received + middle - start, sent + time.perf_counter() - middle
            while drives.recv(0.0) is not None:
                pass
    finally:
        drives.shutdown()
        chain_bus.shutdown()
    return 1e6 * received / n, 1e6 * sent / n


def measure(path: Path) -> dict[str, float]:
    receive, send = master_us()
    return {"network poll": network_us(path), "master receive (6 TPDOs)": receive, "master send (RPDOs, SYNC)": send}


def against(ref: str, tree: Path) -> dict[str, float]:
    """This file run in the worktree `tree` of `ref` (its own modules), on this tree's recording."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, __file__, "--json", "--recorded", str(RECORDED)], cwd=tree, env=env,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--against", metavar="REF", help="also run this bench on git REF (a worktree), alternated")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--recorded", type=Path, default=RECORDED, help=argparse.SUPPRESS)
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # how --against reads a run
    args = parser.parse_args()
    if args.json:
        print(json.dumps(measure(args.recorded)))
        return
    if not args.against:
        for name, us in measure(args.recorded).items():
            print(f"{name}: {us:.1f} µs")
        return
    root = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as d:
        tree = Path(d) / "tree"
        subprocess.run(["git", "-C", str(root), "worktree", "add", "-q", "--detach", str(tree), args.against],
                       check=True)
        try:
            env = {**os.environ, "PYTHONPATH": str(tree)}
            subprocess.run([sys.executable, "-m", "rig.kernels"], cwd=tree, env=env, check=True)  # numba's cache
            runs: list[tuple[dict[str, float], dict[str, float]]] = []
            for _ in range(args.repeats):
                runs.append((against(args.against, tree), measure(args.recorded)))
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], check=True)
    print(f"the twin's CAN exchange, µs, medians of {args.repeats} alternated runs each")
    print(f"| part | {args.against} | this tree | ratio |\n| --- | --- | --- | --- |")
    for name in runs[0][1]:
        before = statistics.median(r[0][name] for r in runs)
        now = statistics.median(r[1][name] for r in runs)
        print(f"| {name} | {before:.1f} | {now:.1f} | {now / before:.2f} |")


if __name__ == "__main__":
    main()
