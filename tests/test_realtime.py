"""Real-time mode: the twin in its own process, reached over udp_multicast CAN and loopback UDP."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from rig.clock import WallClock
from rig.config import RigConfig
from rig.drives import canopen as co
from rig.registry import make_devices
from rig.rig import Rig
from rig.session import twin_process

pytestmark = pytest.mark.serial  # a process paced to the wall clock: the machine to itself



def test_rig_talks_to_a_twin_in_another_process(tmp_path: Path) -> None:
    # a shared 2-core machine stalls the loop beyond the default 50 ms watchdog at times: 0.4 s here
    with twin_process(tmp_path, drives={"watchdog_s": 0.4}) as toml:
        cfg = RigConfig.load(toml)
        cfg.depth.kind = "none"
        clock = WallClock()
        rig = Rig(cfg, clock, make_devices(cfg))
        rig.connect(timeout_s=10.0)
        try:
            rig.enable(timeout_s=2.0)
            assert all(fb.state == co.State.OPERATION_ENABLED for fb in rig.drives.feedback.values())
            wrench, frames = 0, 0
            start = time.monotonic()
            q0 = rig.drives.positions()
            rig.drives.set_positions(q0, rig.kinematics.gravity_torques(q0))
            for _ in range(1000):
                obs = rig.tick()
                wrench += len(obs.wrench)
                frames += obs.markers is not None
            elapsed = time.monotonic() - start
            lateness = np.asarray(clock.lateness)
            p99 = np.percentile(lateness, 99) * 1e3
            print(f"real-time: 1000 ticks in {elapsed:.2f} s, {wrench} F/T records, {frames} tracker frames, "
                  f"late > 1 ms: {np.mean(lateness > 1e-3):.3f}, p99 lateness {p99:.2f} ms")
            # the pacing (never faster than real time) and the lateness are bench_rig's: measured, not asserted
            # how many arrive depends on how fast the twin runs on shared cores (bench_rig measures that); both
            # streams come from its one simulated clock, 1 kHz against 200 Hz, and UDP on loopback loses none
            assert frames > 10 and wrench > 3 * frames and rig.ft.lost == 0, (wrench, frames, rig.ft.lost)
            assert np.abs(rig.drives.positions() - q0).max() < 0.05  # the position hold holds
        finally:
            rig.close()
        assert rig.drives.all_disabled()


def test_realtime_probe_with_the_twin_in_another_process(tmp_path: Path) -> None:
    from contract.probemaths import ProbeProtocol
    from rig.experiment import parse_footholds, probe_session

    # On this 2-core machine the twin, the control loop and the log writer share the cores: the loop stalls
    # up to ~50 ms at times (chunk writes, GC), which the default 50 ms drive watchdog would trip, and a shared
    # CI machine has starved the twin process for over 200 ms.
    with twin_process(tmp_path, {"friction": 0.6}, drives={"watchdog_s": 0.4}) as toml:
        # the same stalls can hold back F/T records and TPDOs: the stream timeouts follow the watchdog
        patient = ProbeProtocol(ft_timeout_s=0.4, can_timeout_s=0.4, tracker_timeout_s=0.4)
        summary, results = probe_session(RigConfig.load(toml), parse_footholds("grid:1x1"), tmp_path / "rt.mcap",
                                         patient, scan_frames=2, realtime=True, progress=False)
    print("real-time probe:", summary)  # its real-time factor is bench_rig's to measure
    assert results[0].outcome == "slipped", results[0].reason
    assert results[0].mu_f == pytest.approx(0.6, abs=0.15)  # late ticks on 2 cores blur the label a little
