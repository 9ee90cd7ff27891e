from __future__ import annotations

from pathlib import Path

import pytest

from contract.errors import ConfigError
from rig.config import RigConfig


def test_virtual_is_complete() -> None:
    cfg = RigConfig.load("virtual")
    assert cfg.mode == "sim" and cfg.virtual and [n.node_id for n in cfg.drives.nodes] == [1, 2, 3]
    assert (cfg.drives.kind, cfg.forcetorque.kind, cfg.tracker.kind, cfg.depth.kind) == ("sim", "sim", "sim", "mujoco")
    assert cfg.forcetorque.port == 49152 and cfg.forcetorque.counts_per_force is None
    assert cfg.forcetorque.gauge_counts == (1e6, 1e6)
    twin = RigConfig.load("twin")
    assert (twin.mode, twin.drives.kind, twin.forcetorque.kind, twin.tracker.kind) == ("twin", "canopen", "netft",
                                                                                       "natnet")


def test_toml_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "rig.toml"
    path.write_text('name = "bench"\nmode = "hardware"\n[sim]\nfriction = 0.6\nterrain = "incline:10"\n'
                    '[drives.bus]\ninterface = "socketcan"\nchannel = "can0"\n[forcetorque]\nhost = "192.168.1.1"\n')
    cfg = RigConfig.load(path)
    assert cfg.sim.friction == 0.6 and cfg.drives.bus.interface == "socketcan" and cfg.name == "bench"
    assert cfg.mode == "hardware" and not cfg.virtual and cfg.depth.kind == "none"
    assert RigConfig.model_validate_json(cfg.model_dump_json()) == cfg  # what a log embeds loads back unchanged


@pytest.mark.parametrize("text, fields", [
    # a real rig's file that forgot its mode: refused, not silently simulated
    ('[drives.bus]\ninterface = "socketcan"\nchannel = "can0"\n[forcetorque]\nhost = "192.168.1.1"\n',
     ["mode 'sim'", "drives.bus.interface", "forcetorque.host", 'mode = "hardware"']),
    ('mode = "hardware"\n[depth]\nkind = "mujoco"\n[drives]\nkind = "sim"\n', ["depth.kind", "drives.kind"]),
    ('mode = "sim"\n[tracker]\nkind = "natnet"\n', ["tracker.kind"]),
    ('mode = "twin"\n[depth]\nkind = "realsense"\n', ["depth.kind"]),
    ('[drives]\nkind = "real"\n', ["drives", "mode"]),  # the old per-device kinds say what replaced them
    ('mode = "lab"\n', ["mode"]),
])
def test_modes_refuse_what_they_cannot_run(tmp_path: Path, text: str, fields: list[str]) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        RigConfig.load(path)
    message = str(err.value)
    assert "\n" not in message and all(f in message for f in fields), message


def test_with_mode_chooses_the_kinds_afresh() -> None:
    hw = RigConfig(mode="hardware")
    assert hw.with_mode("twin").drives.kind == "canopen" and hw.with_mode("sim").forcetorque.kind == "sim"
    assert hw.with_mode("sim").depth.kind == "mujoco"


@pytest.mark.parametrize("text, field", [
    ("[sim]\nfriction = -1\n", "sim.friction"),
    ("[drives.bus]\ninterface = \"usb\"\n", "drives.bus.interface"),
    ("[forcetorque]\nrate_hz = 9000\n", "forcetorque.rate_hz"),
    ("[tracker]\nbogus = 1\n", "tracker.bogus"),
    ("[[drives.nodes]]\njoint = \"a\"\nnode_id = 1\n[[drives.nodes]]\njoint = \"b\"\nnode_id = 1\n"
     "[[drives.nodes]]\njoint = \"c\"\nnode_id = 3\n", "unique"),
    ("[sim\n", "not valid TOML"),
])
def test_invalid_configs_name_the_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        RigConfig.load(path)


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match="no rig config"):
        RigConfig.load("/nonexistent/rig.toml")


def test_the_registry_builds_every_kind_the_configs_take_and_no_other() -> None:
    from typing import get_args

    from rig import registry
    from rig.kinds import DepthKind, DrivesKind, ForceTorqueKind, TrackerKind

    for table, kinds in ((registry.DRIVES, DrivesKind), (registry.FORCETORQUE, ForceTorqueKind),
                         (registry.TRACKERS, TrackerKind), (registry.CAMERAS, DepthKind)):
        assert set(table) == set(get_args(kinds))
    with pytest.raises(ImportError, match=r"not rig\.kinds'"):
        registry._covers({"sim": registry._sim_drives}, DrivesKind, "drives")  # a kind without its factory
