"""Writes a ROS 1 bag with ROS 1's own library: run by Debian's python3 (python3-rosbag, python3-sensor-msgs,
python3-geometry-msgs, python3-tf2-msgs; `make test` installs them), not by footprobe's venv.

    /usr/bin/python3 tests/ros1_bag.py MESSAGES.json OUT.bag

MESSAGES.json: a list of [topic, type, t_ns, fields] in time order, fields as plain JSON (an image's data as a
list of bytes' values), for the types below. Standard library only besides ROS 1's.
"""

import json
import sys

import rosbag
import rospy
from geometry_msgs.msg import PoseStamped, TransformStamped, WrenchStamped
from sensor_msgs.msg import CameraInfo, Image, JointState
from tf2_msgs.msg import TFMessage


def stamp(t_ns):
    return rospy.Time(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def header(msg, t_ns, frame):
    msg.header.stamp = stamp(t_ns)
    msg.header.frame_id = frame
    return msg


def wrench(t, f):
    m = header(WrenchStamped(), t, f["frame"])
    (m.wrench.force.x, m.wrench.force.y, m.wrench.force.z), (m.wrench.torque.x, m.wrench.torque.y,
                                                              m.wrench.torque.z) = f["force"], f["torque"]
    return m


def joints(t, f):
    m = header(JointState(), t, "")
    m.name, m.position, m.velocity, m.effort = f["name"], f["position"], f["velocity"], f["effort"]
    return m


def pose(t, f):
    m = header(PoseStamped(), t, f["frame"])
    p, q = m.pose.position, m.pose.orientation
    (p.x, p.y, p.z), (q.x, q.y, q.z, q.w) = f["position"], f["orientation"]
    return m


def image(t, f):
    m = header(Image(), t, f["frame"])
    m.height, m.width, m.encoding, m.is_bigendian, m.step = f["height"], f["width"], f["encoding"], 0, f["step"]
    m.data = bytes(f["data"])
    return m


def camera_info(t, f):
    m = header(CameraInfo(), t, f["frame"])
    m.height, m.width, m.distortion_model = f["height"], f["width"], f["distortion_model"]
    m.K, m.D, m.R, m.P = f["K"], f["D"], f["R"], f["P"]
    return m


def tf(t, f):
    out = TFMessage()
    for item in f["transforms"]:
        ts = header(TransformStamped(), item["t"], item["parent"])
        ts.child_frame_id = item["child"]
        tr, q = ts.transform.translation, ts.transform.rotation
        (tr.x, tr.y, tr.z), (q.x, q.y, q.z, q.w) = item["translation"], item["rotation"]
        out.transforms.append(ts)
    return out


BUILD = {"geometry_msgs/WrenchStamped": wrench, "sensor_msgs/JointState": joints, "geometry_msgs/PoseStamped": pose,
         "sensor_msgs/Image": image, "sensor_msgs/CameraInfo": camera_info, "tf2_msgs/TFMessage": tf}


def main():
    source, out = sys.argv[1], sys.argv[2]
    with open(source) as f:
        messages = json.load(f)
    with rosbag.Bag(out, "w") as bag:
        for topic, kind, t_ns, fields in messages:
            bag.write(topic, BUILD[kind](t_ns, fields), stamp(t_ns))


if __name__ == "__main__":
    main()
