"""The leg as URDF, from the same constants as the simulator's MJCF (`contract.leg`).

ROS tools draw a robot from `/robot_description` and its joint states (robot_state_publisher, RViz, Foxglove's 3D
panel). The exported bags carry this URDF, so the leg moves in those views as it moved on the rig. Link names are
the MJCF's bodies; the F/T sensor's frame is `ft_sensor` and the foot's centre `foot`, the frames footprobe's
messages name.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

from contract.leg import (
    FOOT_MASS,
    FOOT_RADIUS,
    FT_BELOW_KNEE,
    HIP_HEIGHT,
    HIP_MASS,
    JOINT_AXES,
    JOINT_RANGES,
    LOWER_SHANK_MASS,
    SHANK,
    THIGH,
    THIGH_MASS,
    UPPER_SHANK_MASS,
)

ROBOT = "footprobe_leg"
WORLD_FRAME, BASE_FRAME, SENSOR_FRAME, FOOT_FRAME = "world", "base", "ft_sensor", "foot"
CAMERA_FRAME = "depth_camera"  # the depth camera's optical frame in the logs' transforms and images
# the leg's movable joints as the URDF and the exported /tf name them: joint, parent link, child link, the child's
# origin below its parent (m)
LEG_JOINTS = (("hip_abduction", BASE_FRAME, "hip", 0.0), ("hip_flexion", "hip", "thigh", 0.0),
              ("knee", "thigh", "shank", -THIGH))
EFFORT_LIMIT_NM, VELOCITY_LIMIT_RAD_S = 20.0, 10.0  # URDF requires them; the drives' own limits are in RIG.toml


def _capsule_link(name: str, length: float, radius: float, mass: float) -> str:
    """A link hanging down from its frame: a cylinder of `length`, its mass at the middle (a rod's inertia)."""
    i_xx = mass * (3 * radius**2 + length**2) / 12
    i_zz = mass * radius**2 / 2
    z = -length / 2
    return (f'  <link name="{name}">\n'
            f'    <inertial><origin xyz="0 0 {z:g}"/><mass value="{mass:g}"/>'
            f'<inertia ixx="{i_xx:.6g}" iyy="{i_xx:.6g}" izz="{i_zz:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>\n'
            f'    <visual><origin xyz="0 0 {z:g}"/><geometry><cylinder radius="{radius:g}" length="{length:g}"/>'
            f'</geometry></visual>\n  </link>\n')


def _revolute(name: str, parent: str, child: str, z: float) -> str:
    lo, hi = JOINT_RANGES[name]
    axis = " ".join(map(str, JOINT_AXES[name]))
    return (f'  <joint name={quoteattr(name)} type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 {z:g}"/><axis xyz="{axis}"/>'
            f'<limit lower="{lo:g}" upper="{hi:g}" effort="{EFFORT_LIMIT_NM:g}" velocity="{VELOCITY_LIMIT_RAD_S:g}"/>'
            f'</joint>\n')


def _fixed(name: str, parent: str, child: str, z: float) -> str:
    return (f'  <joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 {z:g}"/></joint>\n')


def leg_urdf() -> str:
    """The leg's URDF: world -> base (HIP_HEIGHT up) -> hip (abduction, x) -> thigh (flexion, y) -> shank (knee, y)
    -> ft_sensor (FT_BELOW_KNEE down) -> foot (the ball's centre, SHANK below the knee)."""
    foot_inertia = 2 / 5 * FOOT_MASS * FOOT_RADIUS**2
    return (
        f'<?xml version="1.0"?>\n<robot name="{ROBOT}">\n'
        f'  <link name="{WORLD_FRAME}"/>\n'
        f'  <link name="{BASE_FRAME}"><visual><geometry><box size="0.08 0.08 0.04"/></geometry></visual></link>\n'
        + _fixed("base_joint", WORLD_FRAME, BASE_FRAME, HIP_HEIGHT)
        + f'  <link name="hip"><inertial><mass value="{HIP_MASS:g}"/>'
        f'<inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial></link>\n'
        + _revolute(*LEG_JOINTS[0])
        + _capsule_link("thigh", THIGH, 0.02, THIGH_MASS)
        + _revolute(*LEG_JOINTS[1])
        + _capsule_link("shank", FT_BELOW_KNEE, 0.015, UPPER_SHANK_MASS)
        + _revolute(*LEG_JOINTS[2])
        + _capsule_link(SENSOR_FRAME, SHANK - FT_BELOW_KNEE - FOOT_RADIUS, 0.012, LOWER_SHANK_MASS)
        + _fixed("ft_sensor_joint", "shank", SENSOR_FRAME, -FT_BELOW_KNEE)
        + f'  <link name="{FOOT_FRAME}">\n'
        f'    <inertial><mass value="{FOOT_MASS:g}"/><inertia ixx="{foot_inertia:.6g}" iyy="{foot_inertia:.6g}" '
        f'izz="{foot_inertia:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>\n'
        f'    <visual><geometry><sphere radius="{FOOT_RADIUS:g}"/></geometry></visual>\n'
        f'    <collision><geometry><sphere radius="{FOOT_RADIUS:g}"/></geometry></collision>\n  </link>\n'
        + _fixed("foot_joint", SENSOR_FRAME, FOOT_FRAME, -(SHANK - FT_BELOW_KNEE))
        + "</robot>\n"
    )
