"""The virtual rig in both its modes - the twin through the protocol clients, and the in-process simulation -
through the device interfaces only: drives, F/T, tracker, depth, faults, friction."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from contract.errors import DeviceError, DriveError
from rig.clock import LockstepClock
from rig.config import RigConfig, SimConfig
from rig.control import FootController
from rig.drives import canopen as co
from rig.registry import make_devices
from rig.rig import Observation, Rig
from rig.sim.bench import SimBench
from rig.twin import VirtualRig


def open_bench(mode: str, sim: SimConfig) -> tuple[SimBench, Rig]:
    cfg = RigConfig(mode=mode, sim=sim)
    twin = VirtualRig(cfg) if mode == "twin" else SimBench(cfg)
    return twin, Rig(twin.config, LockstepClock(twin), make_devices(twin.config, twin))


@pytest.fixture(params=["twin", "sim"])
def bench(request: pytest.FixtureRequest) -> Iterator[tuple[SimBench, Rig]]:
    twin, rig = open_bench(request.param, SimConfig(friction=0.8))
    rig.connect()
    yield twin, rig
    rig.close()
    twin.close()


def press(rig: Rig, ticks: int, fz: float, fx: float = 0.0, xy: np.ndarray | None = None) -> list[Observation]:
    """Press the foot down with fz (N) and push it along +x with fx, holding y by stiffness."""
    ctl = FootController(rig.kinematics)
    obs = rig.tick()
    target = rig.kinematics.foot_position(obs.q) if xy is None else np.array([*xy, 0.0])
    out = []
    for k in range(ticks):
        ramp = min(1.0, k / 300)
        contact = rig.contact_force(obs)  # ground on foot; the foot applies the opposite
        rig.drives.set_torques(ctl.torques(obs.q, obs.qd, target, np.array([fx * ramp, 0, -fz * ramp]),
                                           (fx != 0.0, False, True), None if contact is None else -contact))
        obs = rig.tick()
        out.append(obs)
    return out


def lower_foot(rig: Rig, height: float = 0.03, ticks: int = 400) -> None:
    ctl = FootController(rig.kinematics)
    obs = rig.tick()
    p0 = rig.kinematics.foot_position(obs.q)
    for k in range(ticks):
        target = p0 + (np.array([p0[0], p0[1], height]) - p0) * min(1.0, k / (ticks * 0.7))
        rig.drives.set_torques(ctl.torques(obs.q, obs.qd, target))
        obs = rig.tick()


def test_drives_enable_and_follow_torque_commands(bench: tuple[SimBench, Rig]) -> None:
    twin, rig = bench
    assert all(fb.state == co.State.SWITCH_ON_DISABLED for fb in rig.drives.feedback.values())
    rig.enable()
    assert all(fb.state == co.State.OPERATION_ENABLED for fb in rig.drives.feedback.values())
    lower_foot(rig, 0.06)
    q_true = twin.sim.joint_positions()
    # the encoders read the motor side: off by at most half the backlash plus one count
    b = max(n.backlash for n in twin.config.drives.nodes)
    assert np.all(np.abs(rig.drives.positions() - q_true) <= b / 2 + 1e-4)
    assert twin.sim.foot_position()[2] == pytest.approx(0.06, abs=0.005)
    rig.disable()
    assert rig.drives.all_disabled()
    assert all(d.torque == 0.0 for d in twin.drive_models.values())


def test_ft_reads_the_static_contact_force(bench: tuple[SimBench, Rig]) -> None:
    twin, rig = bench
    with pytest.raises(DeviceError, match="enable"):
        rig.tare(100)  # drives off: nothing holds the leg in the air
    rig.enable()
    lower_foot(rig, 0.05)
    rig.tare(100)
    lower_foot(rig, 0.021)
    obs = press(rig, 900, fz=20.0)
    measured = np.array([rig.kinematics.contact_force(o.q, w.force) for o in obs[-300:] for w in o.wrench])
    truth = twin.sim.foot_contact().force_world
    mean = measured.mean(axis=0)
    print(f"F/T contact force {mean.round(3)} N (std {measured.std(axis=0).round(3)}), MuJoCo {truth.round(3)}")
    assert mean[2] == pytest.approx(20.0, abs=0.5)  # the commanded normal force
    assert np.abs(mean - truth).max() < 0.5  # within the sensor noise and the model's dynamics
    assert measured.std(axis=0)[2] < 0.5


def test_watchdog_faults_a_silent_master(bench: tuple[SimBench, Rig]) -> None:
    twin, rig = bench
    rig.enable()
    twin.step(0.2)  # the master sends nothing for 200 ms
    rig.drives.receive(twin.now_ns())
    assert sorted(rig.drives.faulted()) == [1, 2, 3]
    assert {code for _, code in rig.drives.emcy} == {co.EMCY_WATCHDOG}
    assert all(d.torque == 0.0 for d in twin.drive_models.values())
    with pytest.raises(DriveError, match="FAULT"):
        rig.enable()
    rig.drives.fault_reset()
    rig.tick()
    rig.tick()
    rig.enable()


def test_injected_drive_fault_is_reported(bench: tuple[SimBench, Rig]) -> None:
    twin, rig = bench
    rig.enable()
    twin.faults.can.fault_node = 2
    rig.tick()
    rig.tick()
    assert rig.drives.faulted() == [2] and rig.drives.emcy[-1] == (2, co.EMCY_GENERIC)


def test_ft_packet_loss_and_saturation_are_detected(bench: tuple[SimBench, Rig]) -> None:
    twin, rig = bench
    twin.faults.ft_drop_probability = 0.2
    for _ in range(500):
        rig.tick()
    numbered, sent = twin.ft_delivery()
    dropped = numbered - sent
    assert dropped > 50 and rig.ft.lost == dropped - (numbered - rig.ft.last_rdt)
    twin.faults.ft_drop_probability = 0.0
    twin.faults.ft_saturate = True
    assert all(w.saturated for w in rig.tick().wrench)


def test_tracker_follows_the_markers(bench: tuple[SimBench, Rig]) -> None:
    twin, rig = bench
    tracked = [o for o in (rig.tick() for _ in range(100)) if o.foot_tracked is not None]
    assert len(tracked) >= 15  # 200 Hz of 1 kHz ticks
    err = np.linalg.norm(tracked[-1].foot_tracked - twin.sim.foot_position())
    assert err < 0.002  # 0.2 mm marker noise, 3 markers
    twin.faults.tracker_dropout = 1.0
    obs = [rig.tick() for _ in range(20)]
    assert all(o.markers is None or not o.markers.visible.any() for o in obs)
    assert all(o.foot_tracked is None for o in obs)


def test_depth_frames_see_the_terrain(bench: tuple[SimBench, Rig]) -> None:
    twin, rig = bench
    frames = rig.scan(2)
    assert len(frames) == 2 and frames[0].depth_mm.shape == (480, 640) and frames[0].depth_mm.dtype == np.uint16
    valid = frames[0].depth_mm > 0
    assert 0.1 < valid.mean() < 0.5  # the 0.3 m sample fills the middle of the view
    expected_mm = 1000 * (twin.config.depth.height_above_terrain_m - 0.0)
    assert np.median(frames[0].depth_mm[valid]) == pytest.approx(expected_mm, abs=5)
    # nothing but the terrain: the leg, its markers and the F/T site stay out of the scan
    assert frames[0].depth_mm[valid].min() > expected_mm - 10


def _recording(advance, probe):
    def wrapped(dt: float, idle: object = None) -> None:
        advance(dt, idle)
        probe()
    return wrapped


@pytest.mark.parametrize("ratio, slides", [(0.95, False), (1.05, True)])
def test_friction_is_coulomb(ratio: float, slides: bool) -> None:
    mu = 0.6
    twin, rig = open_bench("sim", SimConfig(friction=mu))  # the physics: one mode is enough
    with twin, rig:
        rig.enable()
        lower_foot(rig, 0.05)
        rig.tare(50)
        lower_foot(rig, 0.021)
        press(rig, 400, fz=20.0)
        track = []
        rig.clock.advance = _recording(rig.clock.advance, lambda: track.append(twin.sim.foot_position()[0]))
        press(rig, 700, fz=20.0, fx=ratio * mu * 20.0)
        moved = track[-1] - track[400]  # creep once the tangential force has ramped up and settled
        contact = twin.sim.foot_contact().force_world
        print(f"tangential {ratio:.2f} mu Fz: foot moved {moved * 1e3:.2f} mm, contact {contact.round(2)}")
        if slides:
            assert moved > 0.01
        else:
            assert abs(moved) < 0.0005 and np.hypot(*contact[:2]) / contact[2] == pytest.approx(ratio * mu, abs=0.02)


def test_depth_frame_drops_are_survived_and_bounded(bench: tuple[SimBench, Rig]) -> None:
    twin, rig = bench
    twin.faults.depth_drop_probability = 0.5
    assert len(rig.scan(3)) == 3  # some frames lost on the way, the scan still completes
    twin.faults.depth_drop_probability = 1.0
    with pytest.raises(DeviceError, match="dropped"):
        rig.scan(2)


@pytest.mark.parametrize("mode", ["twin", "sim"])
def test_devices_used_before_connect_raise_a_named_error(mode: str) -> None:
    from contract.errors import NotConnectedError

    twin, rig = open_bench(mode, SimConfig())
    with twin:
        for call in (rig.drives.send_commands, lambda: rig.drives.receive(0), lambda: rig.ft.receive(0),
                     lambda: rig.tracker.receive(0), rig.camera.true_depth):
            with pytest.raises(NotConnectedError, match="not connected"):
                call()
