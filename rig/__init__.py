"""footprobe's rig side: the devices and their protocol clients, the simulation and the twin, the recorder,
the probe and its sessions. It stands on `contract/`; it never imports `analysis/` or `footprobe/`.

Headless machines: MuJoCo chooses its GL backend when it is first imported, from MUJOCO_GL. The `footprobe`
command sets MUJOCO_GL=egl when it is unset and there is no display (`rig.sim.gl.headless_default`); a
program that imports the rig itself calls that first, or sets MUJOCO_GL, or its depth camera falls back to
open3d ray casting."""
