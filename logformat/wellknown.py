"""Builders for the Foxglove well-known messages footprobe logs (depth, calibration, poses, clouds).

rerun and Foxglove import these natively only under their exact schema names, and only when every
submessage they read is set; these builders always set them.
"""

from __future__ import annotations

import math

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from contract.pinhole import depth_metres


def depth_image(t_ns: int, depth_mm: np.ndarray, frame_id: str) -> RawImage:
    """A 16UC1 depth image in millimetres (0 = no return)."""
    depth = np.ascontiguousarray(depth_mm, dtype="<u2")
    if depth.ndim != 2:
        raise ValueError(f"depth image must be 2-D, got shape {depth.shape}")
    msg = RawImage(frame_id=frame_id, width=depth.shape[1], height=depth.shape[0], encoding="16UC1",
                   step=2 * depth.shape[1], data=depth.tobytes())
    msg.timestamp.FromNanoseconds(t_ns)
    return msg


def camera_calibration(t_ns: int, K: np.ndarray, width: int, height: int, frame_id: str) -> CameraCalibration:
    """Pinhole intrinsics without distortion (the depth camera's images are rectified)."""
    K = np.asarray(K, dtype=float).reshape(3, 3)
    P = np.zeros((3, 4))
    P[:, :3] = K
    msg = CameraCalibration(frame_id=frame_id, width=width, height=height, distortion_model="plumb_bob",
                            D=[0.0] * 5, K=K.ravel().tolist(), R=np.eye(3).ravel().tolist(),
                            P=P.ravel().tolist())
    msg.timestamp.FromNanoseconds(t_ns)
    return msg


def _rotation_to_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w), w >= 0: Shepperd's method on Python floats, a few us per call where scipy's
    Rotation.from_matrix takes ~100 us (it runs for every tracker frame). Written out so that the log format
    needs no MuJoCo."""
    (a, b, c), (d, e, f), (g, h, i) = np.asarray(R, dtype=float).tolist()
    trace = a + e + i
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * s, (h - f) / s, (c - g) / s, (d - b) / s
    elif a > e and a > i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        w, x, y, z = (h - f) / s, 0.25 * s, (b + d) / s, (c + g) / s
    elif e > i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        w, x, y, z = (c - g) / s, (b + d) / s, 0.25 * s, (f + h) / s
    else:
        s = 2.0 * math.sqrt(1.0 + i - a - e)
        w, x, y, z = (d - b) / s, (c + g) / s, (f + h) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return x / n, y / n, z / n, w / n


def frame_transform(t_ns: int, parent: str, child: str, T_parent_child: np.ndarray) -> FrameTransform:
    T = np.asarray(T_parent_child, dtype=float)
    msg = FrameTransform(parent_frame_id=parent, child_frame_id=child)
    msg.timestamp.FromNanoseconds(t_ns)
    msg.translation.x, msg.translation.y, msg.translation.z = (float(v) for v in T[:3, 3])
    q = msg.rotation
    q.x, q.y, q.z, q.w = _rotation_to_quaternion(T[:3, :3])
    return msg


def frame_transforms(t_ns: int, transforms: list[FrameTransform]) -> FrameTransforms:
    for tf in transforms:
        if not tf.HasField("timestamp"):
            tf.timestamp.FromNanoseconds(t_ns)
    return FrameTransforms(transforms=transforms)


def pose_in_frame(t_ns: int, frame_id: str, position: np.ndarray,
                  R: np.ndarray | None = None) -> PoseInFrame:
    msg = PoseInFrame(frame_id=frame_id)
    msg.timestamp.FromNanoseconds(t_ns)
    p = msg.pose.position
    p.x, p.y, p.z = (float(v) for v in position)
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = _rotation_to_quaternion(np.eye(3) if R is None else R)
    return msg


def pose_values(position: np.ndarray, R: np.ndarray | None = None) -> list[float]:
    """A PoseInFrame's floats as its rows take them (`logformat.rows`, the pose's fields in number order): the
    position's x, y, z, then the orientation's x, y, z, w, as `pose_in_frame` sets them."""
    return [*np.asarray(position, dtype=float).tolist(), *_rotation_to_quaternion(np.eye(3) if R is None else R)]


def depth_from_message(msg: RawImage) -> np.ndarray:
    """(H, W) depth in metres, NaN where the sensor had no return."""
    if msg.encoding != "16UC1":
        raise ValueError(f"depth image encoding {msg.encoding!r} is not 16UC1")
    need = msg.height * msg.step
    if msg.step < 2 * msg.width or len(msg.data) < need:
        raise ValueError(f"depth image {msg.width}x{msg.height} step {msg.step} has {len(msg.data)} bytes")
    rows = np.frombuffer(msg.data, dtype="<u2", count=need // 2).reshape(msg.height, msg.step // 2)
    return depth_metres(rows[:, : msg.width])


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """The rotation of the quaternion (x, y, z, w), the order of ROS, Foxglove and scipy, normalised; the identity
    for a zero one (a rotation nobody set)."""
    from scipy.spatial.transform import Rotation

    if x == y == z == w == 0:
        return np.eye(3)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def transform_matrix(msg: FrameTransform) -> np.ndarray:
    T = np.eye(4)
    q = msg.rotation
    T[:3, :3] = quaternion_matrix(q.x, q.y, q.z, q.w)
    T[:3, 3] = [msg.translation.x, msg.translation.y, msg.translation.z]
    return T
