"""Foxglove layouts for footprobe's logs and for the bags `footprobe export` writes (`footprobe layout`).

A layout is the JSON Foxglove imports (Layouts > Import from file): panels by id in `configById`, arranged by the
mosaic tree in `layout`. Each names topics and message paths (`/ft/wrench.fz`); `message_paths` lists them, and the
tests resolve each against a real log and a real exported bag, so a renamed field breaks a test, not a user's view.

Both layouts: the 3D view (the exported bag's has the leg, from /robot_description and /tf; a footprobe log has no
link transforms, so its 3D view shows the tracked foot and the camera), the contact forces, the depth image, the
probe phases and the events as they come.
"""

from __future__ import annotations

import json
import re
from typing import Any

from contract.urdf import WORLD_FRAME
from ros.typestore import DESCRIPTION, STATIC_TF, TOPICS_ROS2


def _plot(title: str, paths: list[str]) -> dict[str, Any]:
    # a panel's title is not a field of the Plot panel's config: each app reads its own key
    return {"foxglovePanelTitle": title, "lichtblickPanelTitle": title,
            "paths": [{"value": p, "enabled": True, "timestampMethod": "receiveTime"} for p in paths],
            "showLegend": True, "legendDisplay": "floating", "isSynced": True}


def _three_d(topics: list[str], urdf_topic: str | None) -> dict[str, Any]:
    config: dict[str, Any] = {
        "followTf": WORLD_FRAME, "followMode": "follow-pose",
        "scene": {"transforms": {"showLabel": False, "axisScale": 0.3}},
        "cameraState": {"distance": 1.0, "perspective": True, "phi": 60, "thetaOffset": 45,
                        "targetOffset": [0, 0, 0.2]},
        "topics": {t: {"visible": True} for t in topics},
        "layers": {"grid": {"visible": True, "layerId": "foxglove.Grid", "instanceId": "grid", "size": 1,
                            "divisions": 20, "frameId": WORLD_FRAME}},
    }
    if urdf_topic:
        config["layers"]["leg"] = {"visible": True, "layerId": "foxglove.Urdf", "instanceId": "leg",
                                   "label": "footprobe leg", "sourceType": "topic", "topic": urdf_topic}
    return config


def layout(kind: str) -> dict[str, Any]:
    """The layout for footprobe's own logs (`log`) or for exported bags (`ros2`)."""
    if kind == "log":
        forces = ["/ft/wrench.fx", "/ft/wrench.fy", "/ft/wrench.fz", "/probe/force_command.fz"]
        joints = [f"/drives/state.position[{k}]" for k in range(3)]  # one DriveStates a tick, joints in order
        three_d = _three_d(["/foot/pose", "/tf", "/depth/image"], None)
        depth, events, mu = "/depth/image", "/probe/events", "/probe/events.mu_f"
    elif kind == "ros2":
        wrench = TOPICS_ROS2["/ft/wrench"][0]
        forces = [f"{wrench}.wrench.force.{a}" for a in "xyz"] + [f"{TOPICS_ROS2['/probe/force_command'][0]}.fz"]
        js = TOPICS_ROS2["/drives/state"][0]
        joints = [f"{js}.position[{k}]" for k in range(3)]
        three_d = _three_d([TOPICS_ROS2["/foot/pose"][0], TOPICS_ROS2["/tracker/markers"][0], "/tf", STATIC_TF,
                            DESCRIPTION], DESCRIPTION)
        depth, events = TOPICS_ROS2["/depth/image"][0], TOPICS_ROS2["/probe/events"][0]
        mu = f"{events}.mu_f"
    else:
        raise ValueError(f"unknown layout {kind!r}: log or ros2")
    return {
        "configById": {
            "3D!leg": three_d,
            "Plot!forces": _plot("contact forces (sensor frame), N; commanded F_z", forces),
            "Plot!joints": _plot("joint positions, rad", joints),
            "Image!depth": {"imageMode": {"imageTopic": depth, "colorMode": "colormap", "colorMap": "turbo"},
                            "cameraState": {}},
            "StateTransitions!phases": {"paths": [{"value": f"{events}.phase", "timestampMethod": "receiveTime"}],
                                        "isSynced": True},
            "Plot!mu": _plot("mu_F at the events", [mu]),
            "RawMessages!events": {"topicPath": events, "diffEnabled": False, "expansion": "all"},
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {
            "direction": "row", "splitPercentage": 50,
            "first": {"direction": "column", "first": "3D!leg", "second": "Image!depth", "splitPercentage": 60},
            "second": {
                "direction": "column", "splitPercentage": 60,
                "first": {"direction": "column", "first": "Plot!forces", "second": "Plot!joints"},
                "second": {"direction": "row", "second": "RawMessages!events",
                           "first": {"direction": "column", "first": "StateTransitions!phases", "second": "Plot!mu"}},
            },
        },
    }


def layout_json(kind: str) -> str:
    return json.dumps(layout(kind), indent=2) + "\n"


_PATH = re.compile(r"^(/[^.{\[]+)(\{[^}]*\})?((?:\.[A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])?)*)$")


def message_paths(config: dict[str, Any]) -> list[tuple[str, list[str]]]:
    """Every (topic, [field, field, ...]) a layout names: plot and state-transition paths, image and raw-message
    topics, and the 3D view's topics and URDF topic. An index ([0]) and a filter ({joint=="knee"}) keep their
    field names; the filter's field is listed as a path of its own."""
    out: list[tuple[str, list[str]]] = []

    def path(value: str) -> None:
        m = _PATH.match(value)
        if not m:
            raise ValueError(f"not a message path: {value!r}")
        topic, filt, fields = m.group(1), m.group(2), m.group(3)
        out.append((topic, [re.sub(r"\[\d+\]$", "", f) for f in fields.split(".")[1:]]))
        if filt:
            out.append((topic, [filt[1:].split("==")[0].strip()]))

    for panel_id, panel in config["configById"].items():
        kind = panel_id.split("!")[0]
        if kind in ("Plot", "StateTransitions"):
            for p in panel["paths"]:
                path(p["value"])
        elif kind == "Image":
            out.append((panel["imageMode"]["imageTopic"], []))
        elif kind == "RawMessages":
            path(panel["topicPath"])
        elif kind == "3D":
            out += [(t, []) for t in panel["topics"]]
            out += [(layer["topic"], []) for layer in panel["layers"].values() if "topic" in layer]
    return out
