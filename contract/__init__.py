"""What the rig and the analysis agree on: the log format (messages, topics, well-known builders), the leg
model, the probe maths, the pinhole, the terrain type and its npz, the output policy, the rerun layout and the
error classes. numpy, pydantic and protobuf only at import: no devices, no MuJoCo, no python-can.

``rig/`` and ``analysis/`` stand on this package; ``footprobe/`` stands on both."""
