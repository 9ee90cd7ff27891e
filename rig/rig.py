"""The rig as the control code sees it: drives, F/T, tracker and depth camera behind their interfaces.

The same object runs a real bench, the twin and the in-process simulation: it receives its devices
(``rig.registry.make_devices`` builds them from the config) and a clock (lock-step or wall clock), and
cannot tell which implementation is behind each. Everything read and sent goes to the recorder.

    devices = make_devices(cfg, bench)
    with Rig(cfg, clock, devices, recorder) as rig:   # connects; on exit (errors, Ctrl-C too) drives off
        rig.enable()
        obs = rig.tick()
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

from contract.errors import DeviceError, DriveError
from contract.leg import HOME, foot_pose_from_markers
from contract.urdf import CAMERA_FRAME, SENSOR_FRAME, WORLD_FRAME
from logformat import wellknown as wk
from logformat.messages.can_pb2 import CanFrameBatch
from logformat.messages.drive_pb2 import DriveCommands, DriveStates
from logformat.messages.markers_pb2 import MarkerSample
from logformat.messages.wrench_pb2 import Wrench
from logformat.rows import RowLayout
from logformat.writer import Recorder
from rig import update
from rig.camera.base import DepthObservation
from rig.clock import Clock
from rig.config import RigConfig
from rig.control import FootController
from rig.drives.base import LOGGED_COMMANDS
from rig.forcetorque.base import WrenchSample
from rig.kinematics import LegKinematics
from rig.registry import Devices
from rig.tracker.base import MarkerObservation

__all__ = ["Observation", "Rig"]

log = logging.getLogger(__name__)


@dataclass
class Observation:
    t_ns: int
    q: np.ndarray  # joint angles from the motor encoders, rad
    qd: np.ndarray
    tau: np.ndarray  # measured joint torques, N m
    wrench: list[WrenchSample] = field(default_factory=list)
    markers: MarkerObservation | None = None
    foot_tracked: np.ndarray | None = None  # foot centre from the markers, world, m
    foot_rotation: np.ndarray | None = None  # and the foot frame's rotation (world = centre + R foot)

    @property
    def latest_wrench(self) -> WrenchSample | None:
        return self.wrench[-1] if self.wrench else None


# The tare's samples may see the weight below the sensor (2 N) turn by this much (N, 25 mrad): its bias is then
# off by 0.05 N at most, 0.002 in mu_F under 25 N. It is the pose that counts, not the joints' speed: against a
# twin process the position loops keep a ripple of 0.02-0.05 rad/s through the backlash (0.3-8 mN over the 100
# ms) and a late TPDO reads as a speed spike; a leg really moving (0.5 rad/s) turns the reading by 0.1 N.
TARE_MOTION_N = 0.05


def tare_motion(kinematics: LegKinematics, poses: np.ndarray, q: np.ndarray) -> float:
    """How far (N) the weight's reading at the tare's poses (ticks, joints) strays from its reading at q."""
    expected = kinematics.expected_unloaded_reading(q)
    return max(float(np.linalg.norm(kinematics.expected_unloaded_reading(p) - expected)) for p in poses)


class Rig:
    def __init__(self, cfg: RigConfig, clock: Clock, devices: Devices, recorder: Recorder | None = None) -> None:
        self.cfg = cfg
        self.clock = clock
        self.period = cfg.drives.sync_period_s
        self.kinematics = LegKinematics()
        load_kernels(self.kinematics)
        self.devices = devices
        self.drives, self.ft, self.tracker, self.camera = devices.all()
        self._frames: list[tuple] = []
        self._last_wrench_ns = 0  # the last /ft/wrench stamp: a stamp never repeats or goes back
        self.recorder = recorder
        self.last_markers: MarkerObservation | None = None
        self.connected = False

    @property
    def recorder(self) -> Recorder | None:
        return self._recorder

    @recorder.setter
    def recorder(self, recorder: Recorder | None) -> None:
        """Where everything read and sent goes (None: nowhere); the raw bus frames too, where there is a bus."""
        self._recorder = recorder
        self._idle = None
        if recorder is not None and self.clock.runs_idle and recorder.write_in_idle():
            self._idle = recorder.idle  # logging in the period's slack (Recorder.write_in_idle)
        self.drives.on_frame = self._on_frame if recorder is not None else None
        if recorder is not None:  # the per-tick topics, as rows (logformat.rows)
            nodes = self.drives.nodes
            joints = {"node_id": [n.node_id for n in nodes], "joint": [n.joint for n in nodes]}
            self._state_rows = recorder.rows("/drives/state", DriveStates, joints, len(nodes))
            self._command_rows = recorder.rows("/drives/command", DriveCommands, joints, len(nodes))
            self._wrench_rows = recorder.rows("/ft/wrench", Wrench, {"frame_id": SENSOR_FRAME})
            self._marker_rows = recorder.rows("/tracker/markers", MarkerSample, {"frame_id": WORLD_FRAME})
            self._marker_ints = marker_ints(self.tracker.n_markers)  # every observation has the tracker's markers
            self._pose_rows = recorder.rows("/foot/pose", PoseInFrame, {"frame_id": WORLD_FRAME})

    # -- lifecycle ----------------------------------------------------------------------------
    def connect(self, timeout_s: float = 2.0) -> None:
        """Open every device, run the drives' start-up (not enabling them), and wait until each one answers."""
        self.drives.connect()
        self.connected = True  # from here on, close() disables the drives and closes what was opened
        self.drives.configure(lambda: self.clock.wait_for_devices(self.period))
        if self.recorder is not None and self.drives.identities:  # what the drives said they are, in the log
            self.recorder.add_metadata(self.recorder.unique_metadata_name("footprobe.devices"), {
                f"drive {node} ({ident.joint})": ident.describe() for node, ident in self.drives.identities.items()})
        self.ft.connect()
        self.tracker.connect()
        self.camera.connect()
        waited = 0.0
        while waited < timeout_s:
            self.tick()
            missing = self._missing()
            if not missing:
                return
            waited += self.period
        raise DeviceError(f"no answer within {timeout_s} s from: {', '.join(missing)}")

    def _missing(self) -> list[str]:
        missing = [f"drive {fb.node_id} ({fb.joint})" for fb in self.drives.feedback.values() if fb.t_ns == 0]
        if self.ft.latest is None:
            missing.append(self.ft.describe())
        if self.tracker.last_frame is None:
            missing.append(self.tracker.describe())
        return missing

    def close(self) -> None:
        """Drives disabled first (also after a fault or Ctrl-C), then every device closed."""
        if not self.connected:
            return
        try:
            self.disable()
        except Exception as exc:  # the bus may be what failed: still close the rest
            log.error("could not disable the drives cleanly: %s", exc)
        finally:
            self.connected = False
            self.camera.disconnect()
            self.tracker.disconnect()
            self.ft.disconnect()
            self.drives.disconnect()

    def __enter__(self) -> Rig:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the control tick ---------------------------------------------------------------------
    def tick(self) -> Observation:
        """Send this tick's commands, let one period pass, read everything that arrived."""
        self.drives.send_commands()
        self._log_commands()
        self.clock.advance(self.period, self._idle)
        t = self.clock.now_ns()
        self.drives.receive(t)
        wrench = self.ft.receive(t)
        markers = self.tracker.receive(t)
        obs = Observation(t, *self.drives.joint_state(), wrench)
        if markers:
            self.last_markers = obs.markers = markers[-1]
            pose = foot_pose_from_markers(obs.markers.positions, obs.markers.visible, self.kinematics.marker_model)
            if pose is not None:
                obs.foot_tracked, obs.foot_rotation = pose
        self._log_tick(obs, markers)
        return obs

    def enable(self, timeout_s: float = 0.5) -> None:
        """Walk every drive to OPERATION ENABLED (holding zero torque)."""
        self.drives.set_torques(np.zeros(3))
        for _ in range(int(timeout_s / self.period)):
            if self.drives.request_enable():
                return
            self.tick()
        states = ", ".join(f"{fb.joint} statusword 0x{fb.statusword:04X}" for fb in self.drives.feedback.values())
        raise DriveError(f"drives not enabled within {timeout_s} s: {states}")

    def disable(self, timeout_s: float = 0.1) -> None:
        """Command "disable voltage" every tick until every drive's feedback confirms it (a few ticks on a rig;
        longer when a loaded bus or a lagging twin delays the TPDOs), at most `timeout_s`."""
        self.drives.disable()
        ticks = max(5, int(timeout_s / self.period))
        for _ in range(ticks):
            self.tick()
            if self.drives.all_disabled():
                return
        log.warning("drives still report OPERATION ENABLED after %d disable ticks", ticks)

    def move_foot(self, target: np.ndarray, ticks: int, q0: np.ndarray | None = None,
                  tick: Callable[[], object] | None = None) -> None:
        """The foot along a straight line to `target` (world, m) in `ticks` control periods, smooth start and
        stop, on the drives' position loops with gravity feed-forward. A straight line rather than a
        joint-space one: the joint line sags between its ends, into a block or along the terrain a resting
        foot lies on. From joint angles `q0` (default: the drives'); `tick` advances one period (default:
        `Rig.tick`; the prober's checks its safety bounds too)."""
        kin = self.kinematics
        q = (self.drives.positions() if q0 is None else q0).copy()
        start = kin.foot_position(q)
        for k in range(1, ticks + 1):
            s = 0.5 - 0.5 * np.cos(np.pi * k / ticks)
            q = kin.inverse(start + s * (target - start), q, iterations=3)
            self.drives.set_positions(q, kin.gravity_torques(q))
            (tick or self.tick)()

    def home(self, speed_m_s: float = 0.1) -> None:
        """Lift the foot to its home pose (`contract.leg.HOME`, 0.1 m above the datum) at about `speed_m_s`."""
        if not self.drives.all_enabled():
            raise DeviceError("home moves the leg with the drives: enable() them first")
        target = self.kinematics.foot_position(HOME)
        distance = float(np.linalg.norm(target - self.kinematics.foot_position(self.drives.positions())))
        self.move_foot(target, max(1, int(max(distance / speed_m_s, 0.2) / self.period)))

    def tare(self, ticks: int = 100) -> None:
        """Zero the F/T in the air at the home pose, the leg held still: the mean reading minus the weight it
        should carry there.

        Always at home: a leg left resting on the terrain (the drives are off while the camera scans) would
        put its contact force into the bias, and every label after it would read that much high (0.87-0.94
        instead of 0.80 on flat ground). The drives hold the pose with their position loop meanwhile."""
        if not self.drives.all_enabled():
            raise DeviceError("tare holds the leg still in the air with the drives: enable() them first")
        if np.linalg.norm(self.kinematics.foot_position(self.drives.positions())
                          - self.kinematics.foot_position(HOME)) > 0.002:
            self.home()
        q = self.drives.positions()
        self.drives.set_positions(q, self.kinematics.gravity_torques(q))
        samples: list[WrenchSample] = []
        still = 0
        for _ in range(int(2.0 / self.period)):  # settle: up to 2 s for 20 still ticks
            still = still + 1 if np.abs(self.tick().qd).max() < 0.005 else 0
            if still >= 20:
                break
        poses = []
        for k in range(10 * ticks):  # `ticks` of samples; longer only while the stream has delivered none
            if k >= ticks and samples:
                break
            obs = self.tick()
            poses.append(obs.q)
            samples += obs.wrench
        if not samples:
            raise DeviceError(f"tare: no F/T sample in {10 * ticks} control periods ({self.ft.describe()})")
        q = self.drives.positions()
        moved = tare_motion(self.kinematics, np.array(poses), q)
        log.debug("tare: the weight's reading moved %.2f mN over %d ticks", 1e3 * moved, len(poses))
        if moved > TARE_MOTION_N:
            raise DeviceError(f"tare needs the leg held still: the weight's reading moved {1e3 * moved:.0f} mN "
                              f"over the samples (at most {1e3 * TARE_MOTION_N:.0f} mN)")
        expected = np.concatenate([self.kinematics.expected_unloaded_reading(q), np.zeros(3)])
        self.ft.tare(samples)
        self.ft.bias = self.ft.bias - expected

    def contact_force(self, obs: Observation) -> np.ndarray | None:
        """Force the ground applies to the foot, world frame, from the latest F/T sample."""
        w = obs.latest_wrench
        return None if w is None else self.kinematics.contact_force(obs.q, w.force)

    def scan(self, frames: int = 30) -> list[DepthObservation]:
        """Depth frames at the camera rate, logged with their calibration and pose."""
        out: list[DepthObservation] = []
        every = max(1, round(1.0 / (self.cfg.depth.rate_hz * self.period)))
        dropped = 0
        while len(out) < frames:
            for _ in range(every):
                obs = self.tick()
            frame = self.camera.grab(obs.t_ns)
            if frame is None:
                dropped += 1
                log.warning("depth frame dropped (%d so far)", dropped)
                if dropped > 2 * frames + 10:
                    raise DeviceError(f"the depth camera dropped {dropped} frames in a row of {frames} wanted")
                continue
            out.append(frame)
            self._log_depth(frame)
        return out

    # -- logging ------------------------------------------------------------------------------
    # write_deferred: with a threaded recorder the messages are built on its thread from the plain values
    # captured here; inline (what sessions use) they are built at once.
    def _on_frame(self, msg: can.Message, sent: bool) -> None:  # installed only with a recorder
        self._frames.append(frame_row(self.clock.now_ns(), msg, sent))

    def _log_commands(self) -> None:
        if self.recorder is None:
            return
        d = self.drives  # the command arrays are the rows as they are (rig.drives.base)
        self._command_rows.append(self.clock.now_ns(), d.command[:LOGGED_COMMANDS].ravel(), d.command_words.ravel())

    def _log_tick(self, obs: Observation, markers: list[MarkerObservation]) -> None:
        rec = self.recorder
        if rec is None:
            return
        if self._frames:
            frames, self._frames = self._frames, []
            rec.write_deferred("/can/frames", lambda: [_can_batch(frames, self.cfg.drives.bus.channel)], obs.t_ns)
        self._state_rows.append(obs.t_ns, self.drives.state.ravel(), self.drives.status.ravel())
        if obs.wrench:
            stamps = wrench_stamps(len(obs.wrench), obs.t_ns, self.cfg.forcetorque.rate_hz, self._last_wrench_ns)
            self._last_wrench_ns = stamps[-1]
            rows = self._wrench_rows
            for w, t_ns in zip(obs.wrench, stamps, strict=True):  # logged at the tick that received them
                rows.append(t_ns, w.values, (w.status, w.rdt_sequence, w.ft_sequence, w.saturated), obs.t_ns)
        for m in markers:  # a row per marker: its index, visibility and the frame's number
            ints = self._marker_ints
            ints[:, 1], ints[:, 2] = m.visible, m.frame_number
            self._marker_rows.extend(m.t_ns, m.positions, ints)
        if obs.foot_tracked is not None and obs.markers is not None:
            self._pose_rows.append(obs.markers.t_ns, wk.pose_values(obs.foot_tracked, obs.foot_rotation), ())

    def _log_depth(self, frame: DepthObservation) -> None:
        rec = self.recorder
        if rec is None:
            return
        t, cfg = frame.t_ns, self.cfg.depth
        tf = wk.frame_transform(t, WORLD_FRAME, CAMERA_FRAME, frame.T_world_camera)
        rec.write("/tf", wk.frame_transforms(t, [tf]), t)
        rec.write("/depth/calibration", wk.camera_calibration(t, frame.K, cfg.width, cfg.height, CAMERA_FRAME), t)
        rec.write("/depth/image", wk.depth_image(t, frame.depth_mm, CAMERA_FRAME), t)


def load_kernels(kinematics: LegKinematics) -> None:
    """Every numba kernel of the tick compiled, or loaded from numba's cache (~0.1 s), before the rig connects:
    on the wall clock a load in the loop would stall it past the drives' watchdog."""
    FootController(kinematics)  # foot_law (LegKinematics loaded its own)
    update.load(kinematics)  # the prober's per-tick update
    foot_pose_from_markers(np.eye(3), np.ones(3, bool), np.eye(3))
    RowLayout(Wrench, {"frame_id": SENSOR_FRAME})  # the logging rows' encoder


def marker_ints(n: int) -> np.ndarray:
    """The /tracker/markers rows' integer columns for a frame of n markers: index, visible, frame number (the
    last two filled per frame)."""
    ints = np.zeros((n, 3), dtype=np.int64)
    ints[:, 0] = np.arange(n)
    return ints


def frame_row(t_ns: int, msg: can.Message, sent: bool) -> tuple[int, int, int, bytes, bool, int]:
    """One frame as the /can/frames batch's columns take it: t_ns, arbitration_id, dlc, data, tx, flags."""
    flags = msg.is_extended_id | msg.is_remote_frame << 1 | msg.is_error_frame << 2  # CanFrameBatch.flags
    return t_ns, msg.arbitration_id, msg.dlc, bytes(msg.data), sent, flags


def _can_batch(frames: list[tuple[int, int, int, bytes, bool, int]], channel: str) -> CanFrameBatch:
    t, cob, dlc, data, sent, flags = zip(*frames, strict=True)
    return CanFrameBatch(channel=str(channel), t_ns=t, arbitration_id=cob, dlc=dlc, data=data, tx=sent, flags=flags)


def wrench_stamps(n: int, t_ns: int, rate_hz: float, previous_ns: int) -> list[int]:
    """Times of `n` records that arrived together at `t_ns`: one sample period apart, ending at `t_ns`, and
    always after the previous record's (a restarted stream's backlog is spread over the time since it). Integer
    ns throughout: a float of ns since 1970 steps by 256 ns."""
    if n == 1 and t_ns > previous_ns:  # the sim's and a 1 kHz stream's every tick
        return [t_ns]
    period = 1e9 / rate_hz
    back = [math.ceil((n - 1 - k) * period) for k in range(n)]  # ns before t_ns, as int(t_ns - x) took them
    if t_ns - back[0] > previous_ns:
        return [t_ns - b for b in back]
    period = (t_ns - previous_ns) / n
    return [previous_ns + max(k + 1, int((k + 1) * period)) for k in range(n)]
