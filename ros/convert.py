"""One bag message -> the footprobe messages it becomes: the wrench, the joint states and commands, the foot pose or
markers, depth and its calibration, and footprobe's own messages; each with its time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import Any

import numpy as np
from google.protobuf.message import Message

from contract.errors import LogError
from contract.leg import JOINTS
from contract.pinhole import to_millimetres
from contract.urdf import SENSOR_FRAME
from logformat import wellknown as wk
from logformat.messages.drive_pb2 import DriveCommands, DriveStates
from logformat.messages.explore_pb2 import ExploreChoice, ExploreProgress
from logformat.messages.markers_pb2 import MarkerSample
from logformat.messages.probe_pb2 import ForceCommand, ProbeEvent
from logformat.messages.wrench_pb2 import Wrench
from logformat.rosmsg import from_fields
from ros import cdr
from ros.bagmap import BagMap, full_type
from ros.tftree import TfTree, rpy_matrix, stamp_ns

DriveKind = tuple[str, type[DriveStates | DriveCommands], tuple[str, str, str]]  # topic, message, its 3 fields
STATE: DriveKind = ("/drives/state", DriveStates, ("position", "velocity", "torque"))
COMMAND: DriveKind = ("/drives/command", DriveCommands, ("target_position", "target_velocity", "target_torque"))


@cache
def _zero_fields(message: str, fields: tuple[str, ...]) -> tuple[str, ...]:
    """The repeated fields of a drives message (by full name) a JointState does not fill."""
    cls = {c.DESCRIPTOR.full_name: c for c in (DriveStates, DriveCommands)}[message]
    return tuple(f.name for f in cls.DESCRIPTOR.fields
                 if f.is_repeated and f.name not in (*fields, "node_id", "joint"))


class Converter:
    """One bag message -> the footprobe messages it becomes, with their times (the recorder stamps the messages
    with those times: cheaper than setting each timestamp here)."""

    def __init__(self, bag_map: BagMap, tree: TfTree | None) -> None:
        self.map = bag_map
        self.tree = tree
        self.bag_joint = {name: k for k, name in enumerate(bag_map.joints[j] for j in JOINTS)}
        self.plans: dict[tuple[str, ...], tuple[list[int], list[int]]] = {}
        self.joint_reader = cdr.JointStateReader()
        self.last_names: object = None
        self.last_plan: tuple[list[int], list[int]] = ([], [])
        self.R = rpy_matrix(bag_map.rig.ft_rotation_rpy_deg)
        self.rotate = not np.allclose(self.R, np.eye(3))
        self.marker_ids: dict[tuple[int, str], int] = {}
        self.seq = 0
        self.frames = 0
        self.no_return = 0  # 32FC1 depth pixels without a return (NaN, inf, <= 0, beyond 16UC1's 65.535 m)
        self.beyond = 0  # of those, finite positive depths beyond 65.535 m: not a distance any depth camera measures
        self.handlers = {
            "wrench": self._wrench, "joint_states": self._joint_states, "joint_commands": self._joint_commands,
            "foot_pose": self._foot_pose, "markers": self._markers, "depth": self._depth,
            "camera_info": self._camera_info, "probe_events": self._own(ProbeEvent, "/probe/events"),
            "force_command": self._own(ForceCommand, "/probe/force_command"),
            "explore_choices": self._own(ExploreChoice, "/explore/choices"),
            "explore_progress": self._own(ExploreProgress, "/explore/progress"),
        }

    def __call__(self, role: str, msg: Any) -> list[tuple[str, Any, int]]:
        return self.handlers[role](msg)

    def attach(self, rec: Any, receive_time: bool) -> None:
        """Write the volume of a bag through the recorder's rows (`Recorder.rows`: a fifth of a protobuf
        object's cost), each at its header's stamp, logged then or, with `receive_time`, at the bag's time."""
        self.rec, self.receive_time = rec, receive_time
        joints = {"node_id": [k + 1 for k in range(len(JOINTS))], "joint": list(JOINTS)}
        self.rows = {"/ft/wrench": rec.rows("/ft/wrench", Wrench, {"frame_id": SENSOR_FRAME}),
                     STATE[0]: rec.rows(STATE[0], DriveStates, joints, len(JOINTS)),
                     COMMAND[0]: rec.rows(COMMAND[0], DriveCommands, joints, len(JOINTS))}
        self.frame_rows: dict[str, tuple[str, Any]] = {}  # topic -> (its frame, its rows): one frame per topic

    def cdr_handlers(self, conns: dict[str, Any]) -> dict[int, Callable[[bytes, int], list[tuple[str, Any, int]]]]:
        """{connection id: handler of its raw CDR payloads} for the roles ros.cdr reads (the volume of a
        bag); the other roles, and ROS 1 payloads, are rosbags' to deserialise first."""
        raw = {"wrench": self._wrench_cdr, "joint_states": self._joint_states_cdr,
               "joint_commands": self._joint_commands_cdr, "markers": self._markers_cdr,
               "force_command": self._force_command_cdr}
        out: dict[int, Callable[[bytes, int], list[tuple[str, Any, int]]]] = {}
        for role, conn in conns.items():
            if getattr(conn.ext, "serialization_format", None) != "cdr":
                continue
            if role == "foot_pose":
                out[conn.id] = self._pose_cdr if full_type(conn.msgtype).endswith("PoseStamped") else \
                    self._transform_cdr
            elif role in raw:
                out[conn.id] = raw[role]
        return out

    # -- the wrench
    def _wrench(self, m: Any) -> list[tuple[str, Any, int]]:
        f, tq = m.wrench.force, m.wrench.torque
        return self._wrench_values(stamp_ns(m.header), (f.x, f.y, f.z, tq.x, tq.y, tq.z))

    def _wrench_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        t, _, v = cdr.wrench_stamped(data)
        v = self._in_shank(t, v)
        self.rows["/ft/wrench"].append(t, v, (0, self.seq, self.seq, False), bag_ns if self.receive_time else t)
        return []

    def _wrench_values(self, t: int, v: tuple[float, ...]) -> list[tuple[str, Any, int]]:
        fx, fy, fz, tx, ty, tz = self._in_shank(t, v)
        out = Wrench(frame_id=SENSOR_FRAME, fx=fx, fy=fy, fz=fz, tx=tx, ty=ty, tz=tz, rdt_sequence=self.seq,
                     ft_sequence=self.seq)
        return [("/ft/wrench", out, t)]

    def _in_shank(self, t: int, v: tuple[float, ...]) -> tuple[float, ...]:
        """A wrench (force, torque) in the shank frame, checked finite, and the next sequence number taken."""
        if self.rotate:
            v = (*(self.R @ v[:3]).tolist(), *(self.R @ v[3:]).tolist())
        if not math.isfinite(sum(v)) and not all(math.isfinite(x) for x in v):  # a sum of huge ones can overflow
            raise LogError(f"a wrench at {t} ns is not finite: {v}")
        self.seq += 1
        return v

    # -- the joints
    def _joint_states(self, m: Any) -> list[tuple[str, Any, int]]:
        return self._drives(stamp_ns(m.header), m.name, m.position, m.velocity, m.effort, STATE)

    def _joint_commands(self, m: Any) -> list[tuple[str, Any, int]]:
        return self._drives(stamp_ns(m.header), m.name, m.position, m.velocity, m.effort, COMMAND)

    def _joint_states_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        return self._drive_rows(*self.joint_reader(data), STATE, bag_ns)

    def _joint_commands_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        return self._drive_rows(*self.joint_reader(data), COMMAND, bag_ns)

    def _drive_rows(self, t: int, names: Any, pos: Any, vel: Any, eff: Any, kind: DriveKind,
                    bag_ns: int) -> list[tuple[str, Any, int]]:
        """A JointState with every joint: a row, as _drives would make its message; else _drives."""
        index = self._plan_for(names)[0]
        if len(index) != len(JOINTS) or len(pos) <= max(index):
            return self._drives(t, names, pos, vel, eff, kind)
        a, b, c = index
        values = [pos[a], pos[b], pos[c]]
        if not math.isfinite(values[0] + values[1] + values[2]):  # NaN and inf carry through a sum
            return self._drives(t, names, pos, vel, eff, kind)  # its error names the joint
        n = max(index)
        for column in (vel, eff):  # a JointState may leave velocity or effort empty: zeros
            values += [column[a], column[b], column[c]] if len(column) > n else \
                [float(column[i]) if len(column) > i else 0.0 for i in index]
        values += (0.0, 0.0, 0.0)  # current
        ints = (0,) * (9 if kind is STATE else 6)  # statusword, mode, error code; controlword, mode
        self.rows[kind[0]].append(t, values, ints, bag_ns if self.receive_time else t)
        return []

    def _plan_for(self, names: Any) -> tuple[list[int], list[int]]:
        """For a JointState's names: the bag indices of the mapped joints present, in footprobe's joint order
        (what readers index by position), and their footprobe indices; made once per list of names."""
        if names is self.last_names:  # the JointStateReader's list, again: the same shape
            return self.last_plan
        key = tuple(names)
        plan = self.plans.get(key)
        if plan is None:
            found = sorted((k, i) for i, name in enumerate(key) if (k := self.bag_joint.get(name)) is not None)
            plan = self.plans[key] = [i for _, i in found], [k for k, _ in found]
        self.last_names, self.last_plan = names, plan
        return plan

    def _drives(self, t: int, names: Any, pos: Any, vel: Any, eff: Any, kind: DriveKind) -> list[tuple[str, Any, int]]:
        """One message of the mapped joints the JointState has (none: nothing): its position, velocity and effort
        in the kind's fields, every other array zeros (a reader takes arrays of one length)."""
        index, ks = self._plan_for(names)
        if not index:
            return []
        position = [float(pos[i]) if len(pos) > i else math.nan for i in index]
        if not all(math.isfinite(x) for x in position):
            bad = next(i for i, x in zip(index, position, strict=True) if not math.isfinite(x))
            raise LogError(f"a joint state at {t} ns has no finite position for {names[bad]!r}")
        velocity = [float(vel[i]) if len(vel) > i else 0.0 for i in index]
        effort = [float(eff[i]) if len(eff) > i else 0.0 for i in index]
        topic, cls, fields = kind
        zeros = [0] * len(index)
        arrays: dict[str, Any] = {fields[0]: position, fields[1]: velocity, fields[2]: effort}
        arrays |= {name: zeros for name in _zero_fields(cls.DESCRIPTOR.full_name, fields)}
        msg = cls(node_id=[k + 1 for k in ks], joint=[JOINTS[k] for k in ks], **arrays)
        return [(topic, msg, t)]

    # -- the tracking
    def _foot_pose(self, m: Any) -> list[tuple[str, Any, int]]:
        if hasattr(m, "pose"):
            p, q = m.pose.position, m.pose.orientation
        else:  # TransformStamped
            p, q = m.transform.translation, m.transform.rotation
        return self._pose_values(stamp_ns(m.header), m.header.frame_id, (p.x, p.y, p.z, q.x, q.y, q.z, q.w))

    def _pose_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        return self._pose_values(*cdr.pose_stamped(data))

    def _transform_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        return self._pose_values(*cdr.transform_stamped(data))

    def _pose_values(self, t: int, frame: str, v: tuple[float, ...]) -> list[tuple[str, Any, int]]:
        if not all(math.isfinite(x) for x in v):
            raise LogError(f"a foot pose at {t} ns is not finite")
        msg = wk.pose_in_frame(t, frame or self.map.frames.world, np.array(v[:3]), wk.quaternion_matrix(*v[3:]))
        return [("/foot/pose", msg, t)]

    def _markers(self, m: Any) -> list[tuple[str, Any, int]]:
        return self._marker_values(stamp_ns(m.header), m.header.frame_id, int(m.frame_number),
                                   [(int(mk.marker_index), str(mk.marker_name),
                                     (mk.translation.x, mk.translation.y, mk.translation.z)) for mk in m.markers])

    def _markers_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        t, frame, number, markers = cdr.markers(data)
        rows = self._frame_rows("/tracker/markers", MarkerSample, frame or self.map.frames.world)
        if rows is None:
            return self._marker_values(t, frame, number, markers)
        self.frames += 1
        number, log_ns = number or self.frames, bag_ns if self.receive_time else t
        for key_index, key_name, xyz in markers:
            rows.append(t, xyz, (self._marker_id(t, key_index, key_name, xyz), True, number), log_ns)
        return []

    def _marker_id(self, t: int, index: int, name: str, xyz: tuple[float, ...]) -> int:
        """A marker's footprobe id, checked finite: 0, 1, ... in the order markers first appear (by index or
        name); the labeller's slip signal is the centroid of frames in which every marker is seen."""
        if not all(math.isfinite(v) for v in xyz):
            raise LogError(f"a marker at {t} ns is not finite")
        return self.marker_ids.setdefault((index, name), len(self.marker_ids))

    def _frame_rows(self, topic: str, cls: type[Message], frame: str) -> Any | None:
        """The topic's rows if `frame` is the one its rows carry (the first message's), else None."""
        have = self.frame_rows.get(topic)
        if have is None:
            have = self.frame_rows.setdefault(topic, (frame, self.rec.rows(topic, cls, {"frame_id": frame})))
        return have[1] if have[0] == frame else None

    def _marker_values(self, t: int, frame: str, number: int,
                       markers: list[tuple[int, str, tuple[float, ...]]]) -> list[tuple[str, Any, int]]:
        """A Markers message as MarkerSamples (ids: _marker_id)."""
        self.frames += 1
        frame, number, out = frame or self.map.frames.world, number or self.frames, []
        for key_index, key_name, (x, y, z) in markers:
            mid = self._marker_id(t, key_index, key_name, (x, y, z))
            out.append(("/tracker/markers", MarkerSample(frame_id=frame, marker_id=mid, x=x, y=y, z=z, visible=True,
                                                         frame_number=number), t))
        return out

    def _force_command_cdr(self, data: bytes, bag_ns: int) -> list[tuple[str, Any, int]]:
        t, frame, probe_id, (fx, fy, fz) = cdr.force_command(data)
        rows = self._frame_rows("/probe/force_command", ForceCommand, frame)
        if rows is not None:
            rows.append(t, (fx, fy, fz), (probe_id,), bag_ns if self.receive_time else t)
            return []
        msg = ForceCommand(frame_id=frame, probe_id=probe_id, fx=fx, fy=fy, fz=fz)
        msg.timestamp.seconds, msg.timestamp.nanos = divmod(t, 1_000_000_000)
        return [("/probe/force_command", msg, t)]

    def _depth(self, m: Any) -> list[tuple[str, Any, int]]:
        t, frame = stamp_ns(m.header), m.header.frame_id.lstrip("/")
        data = np.asarray(m.data, dtype=np.uint8)
        if m.encoding == "32FC1":
            metres = data.view("<f4" if not m.is_bigendian else ">f4").reshape(m.height, -1)[:, : m.width]
            mm = to_millimetres(metres)
            self.no_return += int(np.count_nonzero(mm == 0))
            self.beyond += int(np.count_nonzero((mm == 0) & np.isfinite(metres) & (metres > 0)))
        else:
            mm = data.view("<u2" if not m.is_bigendian else ">u2").reshape(m.height, -1)[:, : m.width]
        out: list[tuple[str, Any, int]] = [("/depth/image", wk.depth_image(t, mm, frame), t)]
        if self.tree is None:  # the import reads the transforms first wherever a depth topic is mapped
            raise LogError(f"{self.map.topics.depth}: a depth image needs the world -> camera transforms "
                           "(map tf or tf_static)")
        T = self.tree.lookup(self.map.frames.world, frame, t)
        if T is None:
            raise LogError(f"no transform from {self.map.frames.world!r} to {frame!r} at {t} ns")
        out.append(("/tf", wk.frame_transforms(t, [wk.frame_transform(t, self.map.frames.world, frame, T)]), t))
        return out

    def _camera_info(self, m: Any) -> list[tuple[str, Any, int]]:
        t = stamp_ns(m.header)
        ros1 = not hasattr(m, "k")  # ROS 1 names the arrays K and D, ROS 2 k and d
        K, D = (m.K, m.D) if ros1 else (m.k, m.d)
        K = np.asarray(K, dtype=float)
        if K.size != 9 or not np.isfinite(K).all():
            raise LogError(f"a camera_info at {t} ns has no finite 3x3 K: {K.tolist()}")
        msg = wk.camera_calibration(t, K.reshape(3, 3), int(m.width), int(m.height), m.header.frame_id.lstrip("/"))
        if len(D):
            msg.distortion_model = m.distortion_model
            msg.D[:] = [float(v) for v in D]
        return [("/depth/calibration", msg, t)]

    def _own(self, cls: type[Message], topic: str) -> Any:
        names = [fd.name for fd in cls.DESCRIPTOR.fields if fd.name not in ("timestamp", "frame_id")]

        def convert(m: Any) -> list[tuple[str, Any, int]]:
            t = stamp_ns(m.header)
            return [(topic, from_fields(cls, {n: getattr(m, n) for n in names}, t, m.header.frame_id), t)]

        return convert
