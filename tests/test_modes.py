"""The rig's three modes: hardware mode end to end against a twin it cannot tell from hardware, sim and twin
agreeing on mu_F, the headless display default, and one twin per set of ports."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from logformat.reader import Log
from rig.config import RigConfig
from rig.experiment import incline_experiment, parse_footholds, probe_session
from rig.session import twin_process
from tests.conftest import PATIENT, REPO, hardware_toml, run_cli


@pytest.mark.serial
def test_hardware_mode_probes_a_twin_it_takes_for_hardware(tmp_path: Path) -> None:
    protocol = tmp_path / "patient.toml"
    protocol.write_text(PATIENT)
    log = tmp_path / "hw.mcap"
    with twin_process(tmp_path, {"friction": 0.6}, drives={"watchdog_s": 0.2}) as twin_toml:
        rig = hardware_toml(RigConfig.load(twin_toml), tmp_path / "rig.toml")
        proc = run_cli("probe", "--rig", str(rig), "--footholds", "grid:1x1", "--scan-frames", "0", "--protocol",
                       str(protocol), "-o", str(log), "--json", timeout=300)
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    with Log.open(log) as lg:
        reasons = [e.reason for e in lg.events() if e.reason]
    print("hardware mode against the twin process:", s, reasons)
    assert s["outcomes"]["slipped"] == 1, reasons
    assert s["mu_f"]["median"] == pytest.approx(0.6, abs=0.15)
    with Log.open(log) as lg:
        assert lg.config()["mode"] == "hardware" and lg.config()["forcetorque"]["port"] == RigConfig.load(
            rig).forcetorque.port  # the configured address, not a rewritten one
        assert "terrain_ground_truth.npz" not in lg.attachment_names()  # nothing was simulated here
        assert "/can/frames" in lg.topics
    info = json.loads(run_cli("info", str(log), "--json", check=True).stdout)
    assert info["mode"] == "hardware"


@pytest.fixture(scope="module")
def both_modes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[dict, dict, Path]]:
    """The same flat probe and incline series (0, 10, 20, 30 deg), seed and protocol in sim and in twin mode."""
    tmp = tmp_path_factory.mktemp("modes")
    out = {}
    for mode in ("sim", "twin"):
        cfg = RigConfig.load(mode if mode == "twin" else "virtual")
        flat, _ = probe_session(cfg, parse_footholds("grid:1x1"), tmp / f"{mode}-flat.mcap", scan_frames=2,
                                progress=False)
        incline = incline_experiment(cfg, [0.0, 10.0, 20.0, 30.0], 1, tmp / f"{mode}-incline.mcap", progress=False)
        out[mode] = (flat, incline, tmp / f"{mode}-flat.mcap")
    return out


def test_sim_and_twin_agree_on_mu_f(both_modes: dict[str, tuple[dict, dict, Path]]) -> None:
    (sim_flat, sim_incline, _), (twin_flat, twin_incline, _) = both_modes["sim"], both_modes["twin"]
    pairs = [("flat", sim_flat["mu_f"]["median"], twin_flat["mu_f"]["median"])]
    pairs += [(f"incline {a['angle_deg']:g}", a["mu_f_median"], b["mu_f_median"])
              for a, b in zip(sim_incline["angles"], twin_incline["angles"], strict=True)]
    for name, s, t in pairs:
        print(f"{name}: sim mu_F {s:.4f}, twin {t:.4f}, difference {abs(s - t):.4f}")
        assert s is not None and t is not None and abs(s - t) <= 0.02, name
    print(f"realtime factor, flat: sim {sim_flat['realtime_factor']}, twin {twin_flat['realtime_factor']}")


def test_sim_logs_the_same_topics_but_the_bus(both_modes: dict[str, tuple[dict, dict, Path]]) -> None:
    with Log.open(both_modes["sim"][2]) as sim, Log.open(both_modes["twin"][2]) as twin:
        assert set(twin.topics) - set(sim.topics) == {"/can/frames"} and set(sim.topics) <= set(twin.topics)
        for topic in sim.topics:
            assert sim.topics[topic].schema == twin.topics[topic].schema
        assert sim.config()["mode"] == "sim" and twin.config()["mode"] == "twin"
        session = next(iter(sim.messages("/session")))[2]
        assert session.rig_kind == "sim"


def _headless_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY",
                                                            "PYOPENGL_PLATFORM")}
    return env | {"RERUN_ANALYTICS": "false"} | extra


def test_incline_runs_headless_with_no_gl_setting(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "footprobe", "incline", "--angles", "0", "--cycles", "1", "-o",
                           str(tmp_path / "i.mcap"), "--json"], capture_output=True, text=True, cwd=REPO,
                          env=_headless_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout)["angles"][0]["outcomes"]["slipped"] == 1
    assert "ray casting" not in proc.stderr  # EGL was chosen: MuJoCo renders


def test_open3d_fallback_survives_several_rigs(tmp_path: Path) -> None:
    """A GL backend that cannot work here (GLFW without a display): every rig after the first used to abort
    the process inside MuJoCo; now the ray-casting fallback serves them all."""
    proc = subprocess.run([sys.executable, "-m", "footprobe", "incline", "--angles", "0,10", "--cycles", "1", "-o",
                           str(tmp_path / "i.mcap"), "--json"], capture_output=True, text=True, cwd=REPO,
                          env=_headless_env(MUJOCO_GL="glfw"), timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stderr.count("ray casting") == 1 and len(json.loads(proc.stdout)["angles"]) == 2


@pytest.mark.serial
def test_a_second_twin_on_the_same_ports_is_refused(tmp_path: Path) -> None:
    with twin_process(tmp_path) as toml:
        same = run_cli("twin", "--rig", str(toml), "--duration", "5", timeout=60)
        cfg = RigConfig.load(toml)  # other F/T and tracker ports, the same CAN group: its drives answer there
        other = tmp_path / "other.toml"
        b = cfg.drives.bus
        other.write_text(f'mode = "twin"\n[drives.bus]\ninterface = "udp_multicast"\nchannel = "{b.channel}"\n'
                         f'port = {b.port}\n[forcetorque]\nport = {cfg.forcetorque.port + 1}\n'
                         f'[tracker]\nport = {cfg.tracker.port + 1}\n')
        bus = run_cli("twin", "--rig", str(other), "--duration", "5", timeout=60)
    for proc, words in ((same, ["F/T port", str(cfg.forcetorque.port), "another twin"]),
                        (bus, ["already answers", "another twin"])):
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and all(w in proc.stderr for w in words), proc.stderr
