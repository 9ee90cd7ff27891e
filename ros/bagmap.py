"""MAP.toml: which topic of a lab's bag plays which part in a footprobe log (`BagMap`), its frames, joints and rig;
and the map of a bag `footprobe export` wrote (`EXPORT_MAP`).

    [topics]
    wrench = "/ati/ft"              # geometry_msgs/msg/WrenchStamped, sensor frame
    joint_states = "/joint_states"  # sensor_msgs/msg/JointState
    foot_pose = "/vicon/foot"       # geometry_msgs/msg/PoseStamped, world frame (or markers = ...)
    [joints]                        # footprobe's joint = the bag's joint name
    hip_abduction = "j1"
    hip_flexion = "j2"
    knee = "j3"
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from contract.configfile import load_toml
from contract.errors import LogError
from contract.leg import FOOT_RADIUS, JOINTS, MASS_BELOW_SENSOR
from contract.probemaths import ProbeProtocol
from ros.typestore import TOPICS_ROS2

Degrees = Annotated[float, Field(ge=-360.0, le=360.0)]  # one turn either way: beyond it, a unit or a typo


def full_type(name: str) -> str:
    """pkg/msg/Type, also for a schema named pkg/Type (ROS 1 style, as some MCAP writers name them)."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


# What each role accepts (ROS 1 types read as pkg/msg/Type too: rosbags names them so).
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "wrench": ("geometry_msgs/msg/WrenchStamped",),
    "joint_states": ("sensor_msgs/msg/JointState",),
    "joint_commands": ("sensor_msgs/msg/JointState",),
    "foot_pose": ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped"),
    "markers": ("mocap4r2_msgs/msg/Markers",),
    "depth": ("sensor_msgs/msg/Image",),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "tf": ("tf2_msgs/msg/TFMessage",),
    "tf_static": ("tf2_msgs/msg/TFMessage",),
    "probe_events": ("footprobe_msgs/msg/ProbeEvent",),
    "force_command": ("footprobe_msgs/msg/ForceCommand",),
    "session": ("footprobe_msgs/msg/SessionInfo",),
    "explore_choices": ("footprobe_msgs/msg/ExploreChoice",),
    "explore_progress": ("footprobe_msgs/msg/ExploreProgress",),
}
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")


class TopicsMap(BaseModel):
    """Which bag topic plays which part. wrench and joint_states are required; the slip is seen in foot_pose or
    markers (without either, the labeller reads it from the forces, less precisely); the DEM needs depth,
    camera_info and tf."""

    model_config = ConfigDict(extra="forbid")

    wrench: str
    joint_states: str
    joint_commands: str | None = None
    foot_pose: str | None = None
    markers: str | None = None
    depth: str | None = None
    camera_info: str | None = None
    tf: str | None = None
    tf_static: str | None = None
    probe_events: str | None = None
    force_command: str | None = None
    session: str | None = None
    explore_choices: str | None = None
    explore_progress: str | None = None

    @model_validator(mode="after")
    def _complete(self) -> TopicsMap:
        if self.depth and not (self.camera_info and (self.tf or self.tf_static)):
            raise ValueError("depth needs camera_info and tf (or tf_static): the DEM needs the intrinsics and the pose")
        return self


class FramesMap(BaseModel):
    model_config = ConfigDict(extra="forbid")

    world: str = Field("world", description="the frame the foot pose, the markers and the DEM are in")


class RigMap(BaseModel):
    """What the labeller needs of the lab's rig beyond the streams."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    ft_rotation_rpy_deg: tuple[Degrees, Degrees, Degrees] = Field(
        (0.0, 0.0, 0.0), description="the F/T sensor frame's orientation in the shank frame (roll, pitch, yaw about "
                                     "x, y, z): the wrench is turned into the shank frame at import")
    mass_below_sensor_kg: float = Field(MASS_BELOW_SENSOR, gt=0.0, lt=10.0,
                                        description="what the sensor carries: the lower shank and the foot")
    foot_radius_m: float = Field(FOOT_RADIUS, gt=0.0, description="the ball foot's radius")

    @field_validator("foot_radius_m")
    @classmethod
    def _our_ball(cls, v: float) -> float:
        if abs(v - FOOT_RADIUS) > 1e-6:
            raise ValueError(f"footprobe's analysis models a {FOOT_RADIUS * 100:g} cm ball "
                             f"(contract.leg.FOOT_RADIUS); a {v * 100:g} cm one is not supported yet")
        return v


class BagMap(BaseModel):
    """MAP.toml: topics, joint names, frames, rig geometry, and the probing protocol's thresholds."""

    model_config = ConfigDict(extra="forbid")

    topics: TopicsMap
    joints: dict[str, str] = Field(default_factory=lambda: {j: j for j in JOINTS})
    frames: FramesMap = Field(default_factory=FramesMap)
    rig: RigMap = Field(default_factory=RigMap)
    protocol: ProbeProtocol | None = Field(None, description="the protocol the probes ran with (its thresholds "
                                                             "label them); the bag's own, else footprobe's defaults")
    terrain: str = Field("", description="a name for the terrain, kept in the log")

    @field_validator("joints")
    @classmethod
    def _every_joint(cls, v: dict[str, str]) -> dict[str, str]:
        if set(v) != set(JOINTS):
            unknown, missing = [k for k in v if k not in JOINTS], [j for j in JOINTS if j not in v]
            got = (f"unknown {_few(unknown)}" if unknown else "") + ("; " if unknown and missing else "") + \
                  (f"missing {', '.join(missing)}" if missing else "")
            raise ValueError(f"[joints] must name exactly {', '.join(JOINTS)} (footprobe's joint = the bag's name); "
                             f"{got}")
        if len(set(v.values())) != len(v):
            raise ValueError("[joints]: two footprobe joints map to the same bag joint")
        return v


def _few(names: list[str], n: int = 3) -> str:
    """The first `n` names (each cut to 40 characters) and how many there are: an error line stays one line."""
    shown = ", ".join(repr(k if len(k) <= 40 else k[:40] + "...") for k in names[:n])
    return shown + (f" and {len(names) - n} more ({len(names)} in all)" if len(names) > n else "")


# The map of a bag `footprobe export` wrote: its topic names.
EXPORT_MAP = BagMap(topics=TopicsMap(
    wrench=TOPICS_ROS2["/ft/wrench"][0], joint_states=TOPICS_ROS2["/drives/state"][0],
    joint_commands=TOPICS_ROS2["/drives/command"][0], foot_pose=TOPICS_ROS2["/foot/pose"][0],
    markers=TOPICS_ROS2["/tracker/markers"][0], depth=TOPICS_ROS2["/depth/image"][0],
    camera_info=TOPICS_ROS2["/depth/calibration"][0], tf=TOPICS_ROS2["/tf"][0], tf_static="/tf_static",
    probe_events=TOPICS_ROS2["/probe/events"][0], force_command=TOPICS_ROS2["/probe/force_command"][0],
    session=TOPICS_ROS2["/session"][0], explore_choices=TOPICS_ROS2["/explore/choices"][0],
    explore_progress=TOPICS_ROS2["/explore/progress"][0]))


def load_map(path: str | Path) -> BagMap:
    """MAP.toml as a BagMap; one-line errors (a TOML syntax error, an unknown key, a missing topic)."""
    return load_toml(BagMap, path, error=LogError, missing=f"no map {path}")
