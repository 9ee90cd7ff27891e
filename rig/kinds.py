"""Every device kind footprobe has, and which modes run it: the names the configs' `kind` fields take and the keys
of the registry's factories (`rig.registry`, which holds the two equal as it loads), as python-can's BACKENDS.

| mode       | drives  | forcetorque | tracker | depth                                   |
|------------|---------|-------------|---------|-----------------------------------------|
| `hardware` | canopen | netft       | natnet  | realsense, azure_kinect or none         |
| `twin`     | canopen | netft       | natnet  | mujoco (default), raycast or none       |
| `sim`      | sim     | sim         | sim     | mujoco (default), raycast or none       |
"""

from __future__ import annotations

from typing import Literal

Mode = Literal["hardware", "twin", "sim"]
DrivesKind = Literal["canopen", "sim"]
ForceTorqueKind = Literal["netft", "sim"]
TrackerKind = Literal["natnet", "sim"]
DepthKind = Literal["mujoco", "raycast", "realsense", "azure_kinect", "none"]
SIMULATED_DEPTH = ("mujoco", "raycast")
REAL_DEPTH = ("realsense", "azure_kinect")


PROTOCOL_KINDS = {"drives": "canopen", "forcetorque": "netft", "tracker": "natnet"}
