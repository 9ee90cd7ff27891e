"""A bag's transforms as a tree: the world -> depth camera pose at a frame's time, from /tf and /tf_static."""

from __future__ import annotations

from typing import Any

import numpy as np

from logformat.wellknown import quaternion_matrix
from ros import cdr


class TfTree:
    """The bag's transforms, to find the world -> camera pose at a depth frame's time (latest at or before, per
    edge; a static edge at any time). Small: the depth camera's chain is all that is asked."""

    def __init__(self) -> None:
        # child -> (parent, times, (x, y, z, qx, qy, qz, qw)): kept as read, a matrix made only where looked up
        self.edges: dict[str, tuple[str, list[int], list[tuple[float, ...]]]] = {}

    def add(self, tf_msg: Any, static: bool) -> None:
        for tf in tf_msg.transforms:
            tr, q = tf.transform.translation, tf.transform.rotation
            self.add_one(stamp_ns(tf.header), tf.header.frame_id, tf.child_frame_id, (tr.x, tr.y, tr.z, q.x, q.y, q.z,
                                                                                    q.w), static)

    def add_cdr(self, data: bytes, static: bool) -> None:
        for t, parent, child, values in cdr.tf_message(data):
            self.add_one(t, parent, child, values, static)

    def add_one(self, t: int, parent: str, child: str, values: tuple[float, ...], static: bool) -> None:
        _, times, poses = self.edges.setdefault(child.lstrip("/"), (parent.lstrip("/"), [], []))
        times.append(-1 if static else t)
        poses.append(values)

    def lookup(self, world: str, frame: str, t_ns: int) -> np.ndarray | None:
        T, node, seen = np.eye(4), frame, set()
        while node != world:
            if node not in self.edges or node in seen:
                return None
            seen.add(node)
            parent, times, poses = self.edges[node]
            i = int(np.searchsorted(times, t_ns, side="right")) - 1 if times[0] != -1 else len(times) - 1
            if i < 0:
                i = 0  # a pose that starts just after the frame: the first one
            x, y, z, *q = poses[i]
            edge = np.eye(4)
            edge[:3, :3] = quaternion_matrix(*q)
            edge[:3, 3] = (x, y, z)
            T, node = edge @ T, parent
        return T


def rpy_matrix(rpy_deg: tuple[float, float, float]) -> np.ndarray:
    r, p, y = np.radians(rpy_deg)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
