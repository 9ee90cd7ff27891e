"""The exported topics, one stream of (log time, CDR bytes) each, read from the log as the bag's writer asks for
the next message: the wrench, the joint states and commands, the foot pose and markers, depth and its camera info,
the camera's and the leg's transforms, and footprobe's own messages (`ros.export` says which message each is).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from functools import partial
from typing import Any

import numpy as np

from contract.errors import LogError
from contract.leg import FT_BELOW_KNEE, HIP_HEIGHT, JOINT_AXES, JOINTS, SHANK
from contract.urdf import BASE_FRAME, FOOT_FRAME, LEG_JOINTS, SENSOR_FRAME, WORLD_FRAME
from logformat.reader import Log
from logformat.rosmsg import to_fields
from ros.cdr import Template, split_ns
from ros.typestore import TF_RATE_HZ, TOPICS_ROS2, USE_INDEX, RosTypes, Stream


def _stamp(m: Any, t_ns: int) -> tuple[int, int]:
    """A header's (sec, nanosec): the sample's own time (what a ROS user reads header.stamp as); the log time, when
    it was received, is the bag's receive time. A message without its own time: the log time."""
    ts = m.timestamp
    return (ts.seconds, ts.nanos) if ts.seconds or ts.nanos else split_ns(t_ns)


class _Templates(dict[Any, Template]):
    """Templates by message shape (frame, joint names, marker count), made as shapes appear."""

    def __init__(self, make: Callable[[Any], Template]) -> None:
        super().__init__()
        self.make = make

    def __missing__(self, key: Any) -> Template:
        self[key] = self.make(key)
        return self[key]


def wrenches(log: Log, ros: RosTypes) -> Stream:
    W, Wrench, V = ros.types["geometry_msgs/msg/WrenchStamped"], ros.types["geometry_msgs/msg/Wrench"], ros.Vector3
    shapes = _Templates(lambda frame: Template(
        partial(ros.serialize, typename="geometry_msgs/msg/WrenchStamped"),
        lambda sec, ns, fx, fy, fz, tx, ty, tz: W(ros.Header(ros.Time(sec, ns), frame),
                                                  Wrench(V(fx, fy, fz), V(tx, ty, tz))), "iI" + "d" * 6))
    for _, t, m in log.messages("/ft/wrench"):
        ts = m.timestamp
        sec, ns = (ts.seconds, ts.nanos) if ts.seconds or ts.nanos else split_ns(t)  # see _stamp
        yield t, shapes[m.frame_id]((sec, ns, m.fx, m.fy, m.fz, m.tx, m.ty, m.tz))


def _joint_template(ros: RosTypes, names: tuple[str, ...]) -> Template:
    JS, n = ros.types["sensor_msgs/msg/JointState"], len(names)
    return Template(partial(ros.serialize, typename="sensor_msgs/msg/JointState"),
                    lambda sec, ns, *v: JS(ros.Header(ros.Time(sec, ns), BASE_FRAME), list(names),
                                           np.array(v[:n]), np.array(v[n:2 * n]), np.array(v[2 * n:])),
                    "iI" + "d" * 3 * n)


def _drive_ticks(log: Log, topic: str, fields: tuple[str, str, str]) -> Iterator[tuple[int, Any, list[float]]]:
    """(log time, message, its three fields' values in JOINTS order, field by field) of a topic of one
    message a tick (every joint in it); an older log of one message per joint goes through _per_tick."""
    first = next((m for _, _, m in log.messages(topic)), None)
    if first is None:
        return
    if sorted(first.joint) != sorted(JOINTS):
        times, values = _per_tick(log, topic, fields)
        for t, v in zip(times.tolist(), values, strict=True):
            yield t, None, v.T.ravel().tolist()
        return
    order: dict[tuple[str, ...], list[int]] = {}
    f0, f1, f2 = fields
    own = list(JOINTS)
    for _, t, m in log.messages(topic):
        if m.joint == own:  # footprobe's own order: the arrays as they are (a C-level compare; slices are
            yield t, m, getattr(m, f0)[:] + getattr(m, f1)[:] + getattr(m, f2)[:]  # twice as quick as unpacking)
            continue
        joints = tuple(m.joint)
        k = order.get(joints)
        if k is None:
            if sorted(joints) != sorted(JOINTS):
                raise LogError(f"{log.path}: a {topic} message at {t} has joints {list(joints)}, not "
                               f"{', '.join(JOINTS)}")
            k = order.setdefault(joints, [joints.index(j) for j in JOINTS])
        a, b, c = getattr(m, f0), getattr(m, f1), getattr(m, f2)
        i, j, n = k
        yield t, m, [a[i], a[j], a[n], b[i], b[j], b[n], c[i], c[j], c[n]]


def _joint_stream(log: Log, ros: RosTypes, topic: str, fields: tuple[str, str, str]) -> Stream:
    tpl = _joint_template(ros, JOINTS)
    for t, m, values in _drive_ticks(log, topic, fields):
        yield t, tpl((*(_stamp(m, t) if m is not None else split_ns(t)), *values))


def joint_states(log: Log, ros: RosTypes) -> Stream:
    return _joint_stream(log, ros, "/drives/state", ("position", "velocity", "torque"))


def joint_commands(log: Log, ros: RosTypes) -> Stream:
    return _joint_stream(log, ros, "/drives/command", ("target_position", "target_velocity", "target_torque"))


def poses(log: Log, ros: RosTypes) -> Stream:
    PS = ros.types["geometry_msgs/msg/PoseStamped"]
    shapes = _Templates(lambda frame: Template(
        partial(ros.serialize, typename="geometry_msgs/msg/PoseStamped"),
        lambda sec, ns, x, y, z, qx, qy, qz, qw: PS(ros.Header(ros.Time(sec, ns), frame),
                                                    ros.Pose(ros.Point(x, y, z), ros.Quaternion(qx, qy, qz, qw))),
        "iI" + "d" * 7))
    for _, t, m in log.messages("/foot/pose"):
        p, q = m.pose.position, m.pose.orientation
        yield t, shapes[m.frame_id]((*_stamp(m, t), p.x, p.y, p.z, q.x, q.y, q.z, q.w))


def markers(log: Log, ros: RosTypes) -> Stream:
    """One Markers message per tracker frame (the samples of one log time), with the markers seen in it (an occluded
    one is left out, as the MOCAP4ROS2 drivers do)."""
    Ms, M = ros.types["mocap4r2_msgs/msg/Markers"], ros.types["mocap4r2_msgs/msg/Marker"]

    def make(shape: tuple[str, int]) -> Template:
        frame, n = shape
        return Template(partial(ros.serialize, typename="mocap4r2_msgs/msg/Markers"),
                        lambda sec, ns, number, *v: Ms(ros.Header(ros.Time(sec, ns), frame), number, [
                            M(USE_INDEX, v[4 * i], "", ros.Point(*v[4 * i + 1: 4 * i + 4])) for i in range(n)]),
                        "iII" + "iddd" * n)

    shapes = _Templates(make)
    frame: list[Any] = []
    for _, t, m in log.messages("/tracker/markers"):
        if frame and t != frame[0][0]:
            yield frame[0][0], _marker_frame(shapes, frame)
            frame = []
        frame.append((t, m))
    if frame:
        yield frame[0][0], _marker_frame(shapes, frame)


def _marker_frame(shapes: _Templates, samples: list[tuple[int, Any]]) -> bytes:
    t, first = samples[0]
    seen = [m for _, m in samples if m.visible]
    values: list[Any] = [*_stamp(first, t), first.frame_number]
    for m in seen:
        values += (m.marker_id, m.x, m.y, m.z)
    return shapes[(first.frame_id, len(seen))](values)


def force_commands(log: Log, ros: RosTypes) -> Stream:
    FC = ros.types[TOPICS_ROS2["/probe/force_command"][1]]
    shapes = _Templates(lambda frame: Template(
        partial(ros.serialize, typename=TOPICS_ROS2["/probe/force_command"][1]),
        lambda sec, ns, pid, fx, fy, fz: FC(ros.Header(ros.Time(sec, ns), frame), pid, fx, fy, fz), "iIIddd"))
    for _, t, m in log.messages("/probe/force_command"):
        yield t, shapes[m.frame_id]((*_stamp(m, t), m.probe_id, m.fx, m.fy, m.fz))


def images(log: Log, ros: RosTypes) -> Stream:
    Image = ros.types["sensor_msgs/msg/Image"]
    for _, t, m in log.messages("/depth/image"):
        yield t, ros.serialize(Image(ros.Header(ros.Time(*_stamp(m, t)), m.frame_id), m.height, m.width, m.encoding,
                                     0, m.step, np.frombuffer(m.data, dtype=np.uint8)), "sensor_msgs/msg/Image")


def camera_infos(log: Log, ros: RosTypes) -> Stream:
    CI, ROI = ros.types["sensor_msgs/msg/CameraInfo"], ros.types["sensor_msgs/msg/RegionOfInterest"]
    for _, t, m in log.messages("/depth/calibration"):
        yield t, ros.serialize(CI(ros.Header(ros.Time(*_stamp(m, t)), m.frame_id), m.height, m.width,
                                  m.distortion_model, np.asarray(m.D, dtype=float), np.asarray(m.K, dtype=float),
                                  np.asarray(m.R, dtype=float), np.asarray(m.P, dtype=float), 0, 0,
                                  ROI(0, 0, 0, 0, False)), "sensor_msgs/msg/CameraInfo")


def _per_tick(log: Log, topic: str, fields: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """An older log's per-joint drive topic as ticks: the times of the first joint's messages, and (ticks, joints,
    fields), each joint's message nearest in time (on a bus they follow the tick)."""
    s = log.series(topic, ("joint", *fields))
    joints = s["joint"].astype(str)
    ref = s["t_ns"][joints == JOINTS[0]]
    out = np.empty((len(ref), len(JOINTS), len(fields)))
    for k, name in enumerate(JOINTS):
        m = joints == name
        if not m.any():
            raise LogError(f"{log.path}: {topic} has no messages of joint {name!r}")
        t = s["t_ns"][m]
        i = np.clip(np.searchsorted(t, ref), 1, len(t) - 1) if len(t) > 1 else np.zeros(len(ref), dtype=np.intp)
        if len(t) > 1:
            i = np.where(np.abs(t[i - 1] - ref) <= np.abs(t[i] - ref), i - 1, i)
        out[:, k, :] = np.stack([s[f][m][i] for f in fields], axis=-1)
    return ref, out


def _transform(ros: RosTypes, t_ns: int, parent: str, child: str, xyz: Iterable[float], quat: Iterable[float]) -> Any:
    return ros.TransformStamped(ros.header(t_ns, parent), child,
                                ros.Transform(ros.Vector3(*xyz), ros.Quaternion(*quat)))


def camera_tf(log: Log, ros: RosTypes) -> Stream:
    TF = ros.types["tf2_msgs/msg/TFMessage"]
    for _, t, m in log.messages("/tf"):
        tfs = [_transform(ros, tf.timestamp.ToNanoseconds() or t, tf.parent_frame_id, tf.child_frame_id,
                          (tf.translation.x, tf.translation.y, tf.translation.z),
                          (tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w)) for tf in m.transforms]
        yield t, ros.serialize(TF(tfs), "tf2_msgs/msg/TFMessage")


def _about(axis: tuple[int, int, int], angle: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of `angle` about a coordinate `axis`."""
    s, c = math.sin(angle / 2), math.cos(angle / 2)
    x, y, z = (s * a if a else 0.0 for a in axis)
    return x, y, z, c


# the movable joints (contract.urdf's): parent, child, origin, axis
LEG_CHAIN = tuple((parent, child, (0.0, 0.0, z), JOINT_AXES[joint]) for joint, parent, child, z in LEG_JOINTS)


def leg_tf(log: Log, ros: RosTypes) -> Stream:
    """The movable joints' transforms, as robot_state_publisher publishes them from the joint states, at
    TF_RATE_HZ (the first tick of each period)."""
    TF = ros.types["tf2_msgs/msg/TFMessage"]
    def build(*v: Any) -> Any:
        return TF([ros.TransformStamped(ros.Header(ros.Time(v[9 * i], v[9 * i + 1]), parent), child, ros.Transform(
            ros.Vector3(*v[9 * i + 2: 9 * i + 5]), ros.Quaternion(*v[9 * i + 5: 9 * i + 9])))
            for i, (parent, child, _, _) in enumerate(LEG_CHAIN)])

    tpl = Template(partial(ros.serialize, typename="tf2_msgs/msg/TFMessage"), build, ("iI" + "d" * 7) * 3)
    period = int(1e9 / TF_RATE_HZ)
    for t, angles in _tick_positions(log, period):
        sec, ns = split_ns(t)
        v: list[Any] = []
        for (_, _, origin, axis), angle in zip(LEG_CHAIN, angles, strict=True):
            v += (sec, ns, *origin, *_about(axis, angle))
        yield t, tpl(v)


def _tick_positions(log: Log, period: int) -> Iterator[tuple[int, list[float]]]:
    """(time, joint positions in JOINTS order) of the first tick of each `period` ns: a message is decoded only
    when its time starts a period (nine in ten at 100 Hz of a 1 kHz loop are not)."""
    if "/drives/state" not in log.topics:
        return
    first = next((m for _, _, m in log.messages("/drives/state")), None)
    last = None
    if first is None or sorted(first.joint) != sorted(JOINTS):  # an older log: one message per joint
        for t, _, values in _drive_ticks(log, "/drives/state", ("position", "velocity", "torque")):
            if t // period != last:
                last = t // period
                yield t, values[:3]
        return
    cls = type(first)
    for t, data in log.raw_messages("/drives/state"):
        if t // period == last:
            continue
        last = t // period
        m = cls.FromString(data)
        k = [list(m.joint).index(j) for j in JOINTS] if tuple(m.joint) != JOINTS else (0, 1, 2)
        yield t, [m.position[i] for i in k]


def static_tf(ros: RosTypes, t_ns: int) -> bytes:
    one = (0.0, 0.0, 0.0, 1.0)
    return ros.serialize(ros.types["tf2_msgs/msg/TFMessage"]([
        _transform(ros, t_ns, WORLD_FRAME, BASE_FRAME, (0, 0, HIP_HEIGHT), one),
        _transform(ros, t_ns, "shank", SENSOR_FRAME, (0, 0, -FT_BELOW_KNEE), one),
        _transform(ros, t_ns, SENSOR_FRAME, FOOT_FRAME, (0, 0, -(SHANK - FT_BELOW_KNEE)), one),
    ]), "tf2_msgs/msg/TFMessage")


def own_messages(log: Log, topic: str, typename: str, ros: RosTypes) -> Stream:
    cls = ros.types[typename]
    for _, t, m in log.messages(topic):
        frame = getattr(m, "frame_id", "")
        yield t, ros.serialize(cls(ros.Header(ros.Time(*_stamp(m, t)), frame), **to_fields(m)), typename)
