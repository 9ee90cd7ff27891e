"""What the rig and the analysis agree on: the log format (messages, topics, well-known builders), the leg
model, the probe maths, the pinhole, the terrain type and its npz, the output policy, the rerun layout and the
error classes. At import: numpy, scipy, numba, pydantic, protobuf and Foxglove's protobuf schemas, nothing else
(no devices, no MuJoCo, no python-can). Inside the functions that need them only: rerun (the viewer), matplotlib
(saving a figure) and grpcio-tools (the schema generator, a developer's tool). tests/test_layers.py holds both lists.

``rig/`` and ``analysis/`` stand on this package; ``footprobe/`` stands on both."""
