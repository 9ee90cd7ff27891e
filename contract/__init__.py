"""What the rig, the analysis, the log format and the ROS conversion agree on: the leg model, the probe maths,
the pinhole, the terrain type and its npz, the contact model, the output policy, the signals, the rerun layout and
the error classes. At import: numpy, scipy, numba and pydantic, nothing else (no devices, no MuJoCo, no python-can,
no protobuf). Inside the functions that need them only: rerun (the viewer) and matplotlib (saving a figure).
tests/test_layers.py holds both lists.

``logformat/`` stands on this package; ``rig/``, ``analysis/`` and ``ros/`` on both; ``footprobe/`` on all."""
