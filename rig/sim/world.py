"""The MuJoCo model of the paper's test bench (§II.E, Fig. 3) and its simulation.

Bench: a 3-DoF leg hangs from a fixed frame, hip 0.45 m above the terrain datum. Hip abduction turns
about x, hip flexion and knee about y. Thigh 0.25 m, shank 0.25 m to the centre of the 4 cm rubber
ball foot. The ATI Mini45 sits in the shank 0.08 m below the knee: the shank is split there into two
bodies welded at the sensor site, so MuJoCo's force/torque sensor reads exactly what the real sensor
carries (the lower shank, the foot and the contact). Three tracking markers sit on the lower shank.
The depth camera looks straight down from ``height_above_terrain_m``; the leg's geoms are in group 1,
which the depth rendering leaves out, as the paper scans the terrain sample at its own station (Fig. 3b).

Friction is Coulomb-accurate: elliptic cones with impratio 10 and noslip iterations hold 0.95 μN
without creep and slide at 1.05 μN (pyramidal cones creep well below the limit).

The foot meets the terrain through contact planes, not through MuJoCo's sphere-heightfield collision. Before
every step the contacts of the ball with the terrain's triangle surface (`contract.contact`, the collision
terrain at `collision_cell_m`) each place a plane, tangent at the contact point, on a mocap body; MuJoCo's
exact sphere-plane contact does the rest. MuJoCo's heightfield collides the ball with each cell's prism on
its own, and the prisms around the one under the ball add contacts on their edges, tilted towards the ball:
on flat ground up to 5.6 deg, so the friction the foot met varied by ±0.03 with where it stood.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from contract.contact import Surface
from contract.leg import (
    FOOT_MASS,
    FOOT_RADIUS,
    FT_BELOW_KNEE,
    HIP_HEIGHT,
    HIP_MASS,
    HOME,
    JOINT_AXES,
    JOINT_RANGES,
    JOINTS,
    LOWER_SHANK_MASS,
    MARKERS,
    SHANK,
    THIGH,
    THIGH_MASS,
    UPPER_SHANK_MASS,
)
from contract.pinhole import depth_extrinsic
from contract.terrain import Terrain, collision_terrain
from rig.camera.config import DepthConfig
from rig.config import SimConfig

LEG_GROUP = 1


def _joint(name: str) -> str:
    """A joint's axis and range attributes, from the leg's constants (the URDF export reads the same)."""
    (lo, hi), axis = JOINT_RANGES[name], JOINT_AXES[name]
    return f'axis="{" ".join(map(str, axis))}" range="{lo} {hi}"'


def _hfield(name: str, terrain: Terrain) -> str:
    ny, nx = terrain.shape
    hx, hy = terrain.half_extent
    zrange = max(float(np.ptp(terrain.heights)), 1e-4)
    return f'<hfield name="{name}" nrow="{ny}" ncol="{nx}" size="{hx} {hy} {zrange} 0.05"/>'


PARK_DEPTH_M = 0.02  # an unused contact plane waits this far below the terrain
CONTACT_PLANES = 4  # the most contacts a ball meets at once on any terrain here (a pit's floor and walls)
_CONTACT_REACH_M = 5e-4  # planes for contacts up to this gap: the foot moves less than that in a step


def bench_xml(terrain: Terrain, sim: SimConfig, depth: DepthConfig) -> str:
    lo = float(terrain.heights.min())
    mu = sim.friction
    fovy = np.degrees(2 * np.arctan(depth.height / (2 * depth.fy)))
    T = depth_extrinsic(depth.T_world_camera, depth.height_above_terrain_m)
    R_mj = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # MuJoCo's camera looks along -z with y up; optical: z, y down
    cam_pos = " ".join(f"{v:.9g}" for v in T[:3, 3])
    cam_axes = " ".join(f"{v:.9g}" for v in (*R_mj[:, 0], *R_mj[:, 1]))
    # parked below the lowest terrain point (inside the model's extent, which the rendering's clip planes scale
    # with), normal up: the foot never comes near
    planes = "\n".join(
        f'<body name="contact{k}" mocap="true" pos="0 0 {lo - PARK_DEPTH_M}"><geom name="contact{k}" type="plane" '
        f'size="0.03 0.03 0.01" group="3" rgba="0.9 0.2 0.2 0.3"/></body>' for k in range(CONTACT_PLANES))
    markers = "\n".join(
        f'<site name="marker{i}" pos="{x} {y} {z}" size="0.004" rgba="1 1 0 1" group="{LEG_GROUP}"/>'
        for i, (x, y, z) in enumerate(MARKERS))
    return f"""
<mujoco model="footprobe_bench">
  <compiler angle="radian"/>
  <option timestep="{sim.timestep_s}" cone="elliptic" impratio="10" noslip_iterations="4" integrator="implicitfast"/>
  <visual><global offwidth="{depth.width}" offheight="{depth.height}"/><map znear="0.05" zfar="3"/></visual>
  <asset>
    {_hfield("terrain_visual", terrain)}
  </asset>
  <default>
    <joint damping="0.05" armature="0.01"/>
    <geom friction="{mu} 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"/>
  </default>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <geom name="terrain_visual" type="hfield" hfield="terrain_visual" pos="0 0 {lo}" group="0" contype="0"
          conaffinity="0" rgba="0.6 0.5 0.4 1"/>
    {planes}
    <camera name="depth" pos="{cam_pos}" xyaxes="{cam_axes}" fovy="{fovy}"/>
    <body name="base" pos="0 0 {HIP_HEIGHT}">
      <geom type="box" size="0.04 0.04 0.02" group="{LEG_GROUP}" contype="0" conaffinity="0"/>
      <body name="hip">
        <joint name="hip_abduction" {_joint("hip_abduction")}/>
        <geom type="cylinder" size="0.03 0.02" euler="0 1.5708 0" mass="{HIP_MASS}" group="{LEG_GROUP}" contype="0"
              conaffinity="0"/>
        <body name="thigh">
          <joint name="hip_flexion" {_joint("hip_flexion")}/>
          <geom type="capsule" fromto="0 0 0 0 0 -{THIGH}" size="0.02" mass="{THIGH_MASS}" group="{LEG_GROUP}"
                contype="0" conaffinity="0"/>
          <body name="shank" pos="0 0 -{THIGH}">
            <joint name="knee" {_joint("knee")}/>
            <geom type="capsule" fromto="0 0 0 0 0 -{FT_BELOW_KNEE}" size="0.015" mass="{UPPER_SHANK_MASS}"
                  group="{LEG_GROUP}" contype="0" conaffinity="0"/>
            <body name="lower_shank" pos="0 0 -{FT_BELOW_KNEE}">
              <site name="ft" size="0.01" group="{LEG_GROUP}"/>
              <geom type="capsule" fromto="0 0 0 0 0 -{SHANK - FT_BELOW_KNEE - FOOT_RADIUS}" size="0.012"
                    mass="{LOWER_SHANK_MASS}" group="{LEG_GROUP}" contype="0" conaffinity="0"/>
              <body name="foot" pos="0 0 -{SHANK - FT_BELOW_KNEE}">
                <geom name="foot" type="sphere" size="{FOOT_RADIUS}" mass="{FOOT_MASS}" group="{LEG_GROUP}"
                      condim="3" rgba="0.1 0.1 0.1 1"/>
                {markers}
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    {"".join(f'<motor name="{j}" joint="{j}" ctrllimited="false"/>' for j in JOINTS)}
  </actuator>
  <sensor>
    <force name="ft_force" site="ft"/>
    <torque name="ft_torque" site="ft"/>
  </sensor>
</mujoco>
"""


def _as_slice(index: list[int]) -> slice | list[int]:
    """A run of consecutive addresses as a slice: reading it is a view, not a fancy-index copy."""
    return slice(index[0], index[-1] + 1) if index == list(range(index[0], index[0] + len(index))) else index


@dataclass
class FootContact:
    force_world: np.ndarray  # force the terrain applies to the foot, N
    in_contact: bool


class Simulation:
    """MuJoCo model + data of the bench with the accessors the device twins need."""

    def __init__(self, terrain: Terrain, sim: SimConfig, depth: DepthConfig) -> None:
        self.terrain = terrain
        self.config = sim
        self.model = mujoco.MjModel.from_xml_string(bench_xml(terrain, sim, depth))
        self._load_heights(terrain)
        coarse = collision_terrain(terrain, sim.collision_cell_m)
        hx, hy = coarse.half_extent
        self.surface = Surface(coarse.heights, coarse.cell_size, -hx, -hy, FOOT_RADIUS, max_reach=_CONTACT_REACH_M)
        self.data = mujoco.MjData(self.model)
        # views into MuJoCo's arrays, made once: the contact planes are placed through them every step
        first = self.model.body("contact0").mocapid[0]  # declared together: consecutive mocap ids
        self._plane_pos = self.data.mocap_pos[first:first + CONTACT_PLANES]
        self._plane_quat = self.data.mocap_quat[first:first + CONTACT_PLANES]
        self._parked = self._plane_pos[0].copy()  # where bench_xml put them
        self._joint_qpos = _as_slice([self.model.joint(j).qposadr[0] for j in JOINTS])
        self._joint_dof = _as_slice([self.model.joint(j).dofadr[0] for j in JOINTS])
        # views where the addresses are consecutive (a slice): MuJoCo's own state, read without a copy
        self._views = (self.data.qpos[self._joint_qpos], self.data.qvel[self._joint_dof]) \
            if isinstance(self._joint_qpos, slice) and isinstance(self._joint_dof, slice) else None
        self._foot_geom = self.model.geom("foot").id
        self._foot_xpos = self.data.geom_xpos[self._foot_geom]  # a view: where the foot is after each step
        self._markers = [self.model.site(f"marker{i}").id for i in range(len(MARKERS))]
        self._ft_site = self.model.site("ft").id
        self._sensor_wrench = self.data.sensordata[0:6]
        self.set_joint_positions(HOME)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def _load_heights(self, terrain: Terrain) -> None:
        # MuJoCo's hfield rows run along +y from -size_y, as the terrain grid's rows do
        hf = self.model.hfield("terrain_visual")
        h = terrain.heights
        lo, span = h.min(), max(float(np.ptp(h)), 1e-4)
        start = hf.adr[0]
        self.model.hfield_data[start:start + h.size] = ((h - lo) / span).ravel()

    def set_joint_positions(self, q: np.ndarray) -> None:
        self.data.qpos[self._joint_qpos] = q
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def step(self, torques: np.ndarray, n: int = 1) -> None:
        self.data.ctrl[:] = torques
        for _ in range(n):
            self._place_contact_planes()
            mujoco.mj_step(self.model, self.data)

    def _place_contact_planes(self) -> None:
        """A plane tangent to the terrain at each of the ball's contacts (where the ball stood at the last
        step's start: it moves far less than the reach in a step); the others parked below the terrain."""
        self.surface.place_planes(self._foot_xpos, _CONTACT_REACH_M, self._plane_pos, self._plane_quat, self._parked)

    def hold(self) -> None:
        """One timestep passes with the leg held still (on its stand): time advances, the state does not."""
        self.data.qvel[:] = 0.0
        self.data.time += self.model.opt.timestep

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self._joint_qpos].copy()

    def joint_views(self) -> tuple[np.ndarray, np.ndarray]:
        """The joints' positions and velocities now: views of MuJoCo's state where the joints' addresses are
        consecutive (they are in this model; else copies), so read them before the next step."""
        if self._views is None:
            return self.joint_positions(), self.joint_velocities()
        return self._views

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self._joint_dof].copy()

    def sensor_wrench(self) -> np.ndarray:
        """Force, then torque, at the F/T site in the site frame: a view of MuJoCo's sensor data (read it before
        the next step)."""
        return self._sensor_wrench

    def sensor_rotation(self) -> np.ndarray:
        return self.data.site_xmat[self._ft_site].reshape(3, 3).copy()

    def marker_positions(self) -> np.ndarray:
        return self.data.site_xpos[self._markers].copy()

    def foot_position(self) -> np.ndarray:
        return self.data.geom_xpos[self._foot_geom].copy()

    def foot_contact(self) -> FootContact:
        total = np.zeros(3)
        found = False
        f6 = np.zeros(6)
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            if self._foot_geom not in (c.geom1, c.geom2):
                continue
            mujoco.mj_contactForce(self.model, self.data, i, f6)
            frame = c.frame.reshape(3, 3)
            f = frame.T @ f6[:3]  # contact frame -> world; the force geom1 applies... on geom2
            total += f if c.geom2 == self._foot_geom else -f
            found = True
        return FootContact(total, found)

    def gravity_torques(self) -> np.ndarray:
        return self.data.qfrc_bias[self._joint_dof].copy()  # at rest: gravity (plus Coriolis when moving)
