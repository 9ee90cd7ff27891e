"""ros.cdr against rosbags, the library it speeds up: every template's bytes are rosbags' bytes, and every
reader gives the values rosbags decodes, for frames, joint names and marker counts of any shape."""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from ros import cdr
from ros.typestore import typestore

STORE = typestore()
T = STORE.types
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
names = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)
stamps = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))


def _ser(typename: str) -> Any:
    return partial(STORE.serialize_cdr, typename=typename)


def _header(sec: int, ns: int, frame: str) -> Any:
    return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, ns), frame)


def _wrench(sec: int, ns: int, frame: str, *v: float) -> Any:
    V = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/WrenchStamped"](_header(sec, ns, frame),
                                               T["geometry_msgs/msg/Wrench"](V(*v[:3]), V(*v[3:])))


@given(stamps, names, st.lists(finite, min_size=6, max_size=6))
def test_the_wrench_template_writes_rosbags_bytes_and_the_reader_reads_them(stamp: tuple[int, int], frame: str,
                                                                           v: list[float]) -> None:
    tpl = cdr.Template(_ser("geometry_msgs/msg/WrenchStamped"), lambda s, n, *x: _wrench(s, n, frame, *x),
                       "iI" + "d" * 6)
    ours = tpl((*stamp, *v))
    assert ours == bytes(STORE.serialize_cdr(_wrench(*stamp, frame, *v), "geometry_msgs/msg/WrenchStamped"))
    t, f, values = cdr.wrench_stamped(ours)
    assert (t, f, list(values)) == (stamp[0] * 1_000_000_000 + stamp[1], frame, v)


@given(stamps, names, st.lists(st.tuples(names, finite, finite, finite), max_size=5),
       st.booleans(), st.booleans())
def test_joint_states_of_any_shape_read_as_rosbags_reads_them(stamp: tuple[int, int], frame: str,
                                                              joints: list[tuple[str, float, float, float]],
                                                              no_velocity: bool, no_effort: bool) -> None:
    name = [j[0] for j in joints]
    pos, vel, eff = (np.array([j[k] for j in joints], dtype=float) for k in (1, 2, 3))
    vel, eff = (np.array([]) if empty else a for a, empty in ((vel, no_velocity), (eff, no_effort)))
    msg = T["sensor_msgs/msg/JointState"](_header(*stamp, frame), name, pos, vel, eff)
    data = bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    reader = cdr.JointStateReader()
    for _ in range(2):  # the cursor, then the shape it learnt
        t, n, p, v, e = reader(data)
        assert (t, n) == (stamp[0] * 1_000_000_000 + stamp[1], name)
        assert (list(p), list(v), list(e)) == (pos.tolist(), vel.tolist(), eff.tolist())
    other = T["sensor_msgs/msg/JointState"](_header(*stamp, frame + "x"), name, pos, vel, eff)
    assert reader(bytes(STORE.serialize_cdr(other, "sensor_msgs/msg/JointState")))[1] == name  # another shape


def test_the_joint_state_template_writes_rosbags_bytes() -> None:
    joints = ("hip_abduction", "hip_flexion", "knee")
    JS = T["sensor_msgs/msg/JointState"]
    tpl = cdr.Template(_ser("sensor_msgs/msg/JointState"), lambda s, n, *v: JS(
        _header(s, n, "base"), list(joints), np.array(v[:3]), np.array(v[3:6]), np.array(v[6:])), "iI" + "d" * 9)
    rng = np.random.default_rng(1)
    for _ in range(20):
        v = rng.normal(size=9).tolist()
        want = JS(_header(12, 34, "base"), list(joints), np.array(v[:3]), np.array(v[3:6]), np.array(v[6:]))
        assert tpl((12, 34, *v)) == bytes(STORE.serialize_cdr(want, "sensor_msgs/msg/JointState"))


@given(stamps, names, st.integers(0, 2**32 - 1), st.lists(st.tuples(st.integers(-(2**31), 2**31 - 1), names,
                                                                    finite, finite, finite), max_size=6))
def test_markers_read_as_rosbags_reads_them(stamp: tuple[int, int], frame: str, number: int,
                                            markers: list[tuple[int, str, float, float, float]]) -> None:
    M, P = T["mocap4r2_msgs/msg/Marker"], T["geometry_msgs/msg/Point"]
    msg = T["mocap4r2_msgs/msg/Markers"](_header(*stamp, frame), number,
                                         [M(1, i, n, P(x, y, z)) for i, n, x, y, z in markers])
    t, f, fn, out = cdr.markers(bytes(STORE.serialize_cdr(msg, "mocap4r2_msgs/msg/Markers")))
    assert (t, f, fn) == (stamp[0] * 1_000_000_000 + stamp[1], frame, number)
    assert [(i, n, list(p)) for i, n, p in out] == [(i, n, [x, y, z]) for i, n, x, y, z in markers]


@given(stamps, names, names, st.lists(finite, min_size=7, max_size=7))
def test_poses_and_transforms_read_as_rosbags_reads_them(stamp: tuple[int, int], frame: str, child: str,
                                                         v: list[float]) -> None:
    P, Q = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    pose = T["geometry_msgs/msg/PoseStamped"](_header(*stamp, frame), T["geometry_msgs/msg/Pose"](P(*v[:3]),
                                                                                                 Q(*v[3:])))
    tf = T["geometry_msgs/msg/TransformStamped"](_header(*stamp, frame), child, T["geometry_msgs/msg/Transform"](
        T["geometry_msgs/msg/Vector3"](*v[:3]), Q(*v[3:])))
    want = (stamp[0] * 1_000_000_000 + stamp[1], frame, v)
    t, f, values = cdr.pose_stamped(bytes(STORE.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped")))
    assert (t, f, list(values)) == want
    t, f, values = cdr.transform_stamped(bytes(STORE.serialize_cdr(tf, "geometry_msgs/msg/TransformStamped")))
    assert (t, f, list(values)) == want


@given(st.lists(st.tuples(stamps, names, names, st.lists(finite, min_size=7, max_size=7)), max_size=4))
def test_tf_messages_read_as_rosbags_reads_them(transforms: list) -> None:
    Q, V = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    msg = T["tf2_msgs/msg/TFMessage"]([T["geometry_msgs/msg/TransformStamped"](
        _header(*stamp, parent), child, T["geometry_msgs/msg/Transform"](V(*v[:3]), Q(*v[3:])))
        for stamp, parent, child, v in transforms])
    out = cdr.tf_message(bytes(STORE.serialize_cdr(msg, "tf2_msgs/msg/TFMessage")))
    assert [(t, p, c, list(v)) for t, p, c, v in out] == [
        (s[0] * 1_000_000_000 + s[1], parent, child, v) for s, parent, child, v in transforms]


def test_a_truncated_payload_is_an_error_not_other_values() -> None:
    data = bytes(STORE.serialize_cdr(_wrench(1, 2, "ft", 1, 2, 3, 4, 5, 6), "geometry_msgs/msg/WrenchStamped"))
    for cut in (3, 10, 17, len(data) - 1):
        try:
            out = cdr.wrench_stamped(data[:cut])
        except (ValueError, Exception) as exc:  # struct.error is an Exception; a bad string a ValueError
            assert not isinstance(exc, (KeyboardInterrupt, SystemExit))
        else:
            raise AssertionError(f"{cut} bytes read as {out}")
