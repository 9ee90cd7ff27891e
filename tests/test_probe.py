"""Complete probes on the virtual rig in lock-step: labels, inclines, shapes, and safe aborts."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.labels import label_log
from contract.contact import capacity_one_contact, sweep_label
from contract.probemaths import ProbeProtocol
from logformat.messages.probe_pb2 import ProbeEvent
from logformat.reader import Log
from logformat.writer import Recorder
from rig.config import RigConfig, SimConfig
from rig.drives import canopen as co
from rig.probe import Prober
from rig.session import open_rig
from rig.sim.bench import Faults
from tests.conftest import REPO, Output, run_cli


def probe_once(terrain: str, mu: float, x: float = 0.0, y: float = 0.0, faults: Faults | None = None,
               recorder: Recorder | None = None):
    cfg = RigConfig(sim=SimConfig(friction=mu, terrain=terrain))
    with open_rig(cfg, recorder, faults=faults) as (rig, twin):
        rig.enable()
        rig.tare(50)
        z = float(twin.terrain.height_at(x, y))
        result = Prober(rig).probe(x, y, surface_z=z)
        return result, rig, twin


def test_flat_foothold_gives_the_friction_coefficient() -> None:
    res, rig, _ = probe_once("flat", 0.8)
    print(f"flat, mu 0.8: {res.outcome}, mu_F {res.mu_f:.3f}")
    assert res.outcome == "slipped" and res.mu_f == pytest.approx(0.8, abs=0.05)
    assert rig.drives.all_disabled()  # closed safely


@pytest.mark.parametrize("angle", [20.0])
def test_incline_agrees_with_the_forward_model_of_the_sweep(angle: float) -> None:
    """The label is where the turning, growing force first exceeds what the contact bears in the direction it
    points (contract.contact.sweep_label), a little above the planar formula's downhill minimum."""
    res, _, _ = probe_once(f"incline:{angle:g}", 0.8)
    a = np.radians(angle)
    p = ProbeProtocol()
    theta = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    swept, _ = sweep_label(capacity_one_contact(np.array([-np.sin(a), 0.0, np.cos(a)]), 0.8, theta),
                           p.tangential_ramp_per_s, p.rotation_hz, p.start_direction_rad, p.max_mu)
    print(f"incline {angle}: mu_F {res.mu_f:.3f} (swept {swept:.3f}, planar {np.tan(np.arctan(0.8) - a):.3f}), "
          f"slip direction {np.degrees(res.slip_direction):.0f} deg")
    assert res.outcome == "slipped"
    assert res.mu_f == pytest.approx(swept, abs=0.02)
    assert abs(np.cos(res.slip_direction) + 1) < 0.2  # downhill: the incline rises along +x


def test_steep_incline_slips_in_the_normal_ramp() -> None:
    res, _, _ = probe_once("incline:40", 0.8)
    assert res.outcome == "slipped_normal"


def test_concave_resists_more_than_convex(tmp_path: Path) -> None:
    """A bowl and a cap of the same curvature, probed at their centres (both locally flat)."""
    c = (np.arange(301) - 150) * 1e-3
    X, Y = np.meshgrid(c, c)
    R, depth = 0.035, 0.01
    h = np.zeros_like(X)
    for cx, sign in ((-0.06, -1.0), (0.06, 1.0)):
        r2 = (X - cx) ** 2 + Y**2
        inside = r2 < R**2 - (R - depth) ** 2
        h[inside] = sign * (np.sqrt(R**2 - r2[inside]) - (R - depth))
    path = tmp_path / "bowl_cap.npz"
    np.savez(path, heights=h - h.min(), cell_size=1e-3)
    bowl, _, _ = probe_once(str(path), 0.5, x=-0.06)
    cap, _, _ = probe_once(str(path), 0.5, x=0.06)
    print(f"mu 0.5: concave {bowl.outcome} {bowl.mu_f:.3f}, convex {cap.outcome} {cap.mu_f:.3f}")
    assert bowl.outcome == cap.outcome == "slipped" and bowl.mu_f > cap.mu_f + 0.05


@pytest.mark.parametrize("fault, reason", [
    (Faults(ft_drop_probability=1.0), "F/T stream lost"),
    (Faults(ft_drop_probability=0.3), "records missing"),  # sequence gaps, the stream still flowing
    (Faults(tracker_dropout=1.0), "tracker dropout"),
])
def test_sensor_faults_abort_safely(fault: Faults, reason: str, tmp_path: Path) -> None:
    cfg = RigConfig(sim=SimConfig(friction=0.8))
    log = tmp_path / "fault.mcap"
    with Recorder(log, rig_config=cfg) as rec, open_rig(cfg, rec) as (rig, twin):
        rig.enable()
        rig.tare(50)
        prober = Prober(rig)
        twin.faults.tracker_dropout = fault.tracker_dropout
        twin.faults.ft_drop_probability = fault.ft_drop_probability
        res = prober.probe(0.0, 0.0, surface_z=0.0)
        assert res.outcome == "aborted" and reason in res.reason
        assert rig.drives.all_disabled()
    with Log.open(log) as lg:
        aborts = [e for e in lg.events() if e.kind == ProbeEvent.ABORT]
        assert len(aborts) == 1 and reason in aborts[0].reason


@pytest.mark.parametrize("bound, reason", [({"force_limit_n": 15.0}, r"approach: force limit: \|F\| = (\d+\.\d) N$"),
                                           ({"joint_limit_margin_rad": 0.9}, r"swing: joint limit: q = ")])
def test_the_force_and_joint_bounds_abort_with_the_drives_off(bound: dict[str, float], reason: str) -> None:
    """A force limit below the contact's impact (20-25 N on landing) stops the approach at the record over it;
    joint limits narrowed past the leg's pose stop it where it stands. Either way the drives end disabled."""
    cfg = RigConfig(sim=SimConfig(friction=0.8))
    with open_rig(cfg) as (rig, _):
        rig.enable()
        rig.tare(50)
        res = Prober(rig, ProbeProtocol(**bound)).probe(0.0, 0.0, surface_z=0.0)
        found = re.match(reason, res.reason)
        assert res.outcome == "aborted" and found, res.reason
        assert not found.groups() or 15.0 < float(found[1]) < 30.0  # the first record over the limit
        assert rig.drives.all_disabled()


@pytest.mark.parametrize("mode, what, reason", [("sim", "drive", "drive fault"), ("twin", "drive", "drive fault"),
                                                ("twin", "can", "CAN feedback lost")])
def test_drive_and_bus_faults_abort_safely(mode: str, what: str, reason: str) -> None:
    cfg = RigConfig(mode=mode, sim=SimConfig(friction=0.8))
    with open_rig(cfg) as (rig, twin):
        rig.enable()
        rig.tare(50)
        if what == "drive":
            twin.faults.can.fault_node = 2
        else:
            twin.faults.can.drop_probability = 1.0
        res = Prober(rig).probe(0.0, 0.0, surface_z=0.0)
        assert res.outcome == "aborted" and reason in res.reason
        twin.faults.can.drop_probability = 0.0
        rig.tick()
        rig.tick()
        if what == "drive":  # the bus still works: the rig disabled every drive
            assert rig.drives.all_disabled()
        # the twin's drives stopped pushing: faulted, disabled, or (the bus lost) tripped by their watchdog
        twin.step(0.1)
        assert all(d.torque == 0.0 for d in twin.drive_models.values())
        assert all(d.state != co.State.OPERATION_ENABLED for d in twin.drive_models.values())


def test_probe_cli_json_and_log(tmp_path: Path) -> None:
    log = tmp_path / "p.mcap"
    proc = run_cli("probe", "--footholds", "grid:1x1", "--friction", "0.6", "--seed", "3", "--scan-frames", "2",
                   "-o", str(log), "--json", check=True, timeout=600)
    s = json.loads(proc.stdout)
    assert s["probes"] == 1 and s["outcomes"]["slipped"] == 1 and s["log"] == str(log)
    assert s["mu_f"]["median"] == pytest.approx(0.6, abs=0.05)
    assert {"sim_time_s", "wall_time_s", "realtime_factor"} <= set(s)
    with Log.open(log) as lg:
        topics = set(lg.topics)
        assert {"/probe/events", "/ft/wrench", "/drives/state", "/tracker/markers", "/depth/image",
                "/probe/force_command"} <= topics
        assert "/can/frames" not in topics  # sim mode has no bus: no raw frames (twin mode logs them)
        assert "terrain_ground_truth.npz" in lg.attachment_names() and lg.config()["sim"]["friction"] == 0.6
        result = next(e for e in lg.events() if e.kind == ProbeEvent.RESULT)
        assert result.mu_f == pytest.approx(s["mu_f"]["median"]) and result.target_x == 0.0


def test_ctrl_c_leaves_a_readable_log(tmp_path: Path) -> None:
    log = tmp_path / "int.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "footprobe", "probe", "--footholds", "grid:3x3", "-o", str(log)],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    stderr = Output(proc.stderr)
    stderr.wait_for("| 1/9")  # the first probe is done: the drives are enabled for the second
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    err = stderr.rest()
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    with Log.open(log) as lg:  # closed with its index
        assert lg.topics["/drives/state"].count > 0
        states = lg.series("/drives/state")
        assert np.all((states["statusword"][-3:] & 0x6F) != 0x27)  # the last states: not OPERATION ENABLED


def test_incline_cli(tmp_path: Path) -> None:
    out = tmp_path / "incline.mcap"
    proc = run_cli("incline", "--angles", "10,40", "--cycles", "1", "--friction", "0.8", "-o", str(out), "--json",
                   check=True, timeout=900)
    r = json.loads(proc.stdout)
    assert r["friction"] == 0.8 and [a["angle_deg"] for a in r["angles"]] == [10.0, 40.0]
    ten, forty = r["angles"]
    assert ten["cycles"] == 1 and ten["outcomes"]["slipped"] == 1
    assert ten["mu_median"] == pytest.approx(0.8, abs=0.05)
    assert forty["outcomes"]["slipped_normal"] == 1 and forty["mu_median"] is None
    assert {"mu_f_median", "mu_f_iqr", "outliers"} <= set(ten)
    png = Path(r["plot"])
    assert png.exists() and png.read_bytes()[:4] == b"\x89PNG"
    with Log.open(out) as lg:
        kinds = [e.kind for e in lg.events() if e.kind in (ProbeEvent.PROBE_START, ProbeEvent.RESULT)]
        # one log, two simulations, one time line: the second starts after the first ended
        assert kinds == [ProbeEvent.PROBE_START, ProbeEvent.RESULT] * 2
    # every probe of the log has its own id, so the offline labels find both (the ids restarted at each angle)
    labels, _ = label_log(out)
    assert [(lb.foothold_id, lb.outcome) for lb in labels] == [("incline10_000", "slipped"),
                                                                ("incline40_000", "slipped_normal")]
    assert labels[0].mu_f == pytest.approx(ten["mu_f_median"], abs=0.01)


@pytest.mark.parametrize("args, message", [
    (["probe", "--rig", "/nonexistent.toml"], "no rig config"),
    (["probe", "--footholds", "grid:0x3"], "at least 1 x 1"),
    (["probe", "--footholds", "nope.csv"], "no file"),
    (["incline", "--friction", "-1", "--cycles", "1", "--angles", "0"], "--friction: -1 must be > 0"),
])
def test_probe_commands_refuse_bad_input_clearly(args: list[str], message: str, tmp_path: Path) -> None:
    proc = run_cli(*args, "-o", str(tmp_path / "x.mcap"))
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_protocol_file_errors_name_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "p.toml"
    bad.write_text('fz_max_n = "heavy"\n')
    proc = run_cli("probe", "--protocol", str(bad), "-o", str(tmp_path / "x.mcap"))
    assert proc.returncode == 2 and "fz_max_n" in proc.stderr and "Traceback" not in proc.stderr


def _rough_terrain(path: Path) -> Path:
    """12 mm of smooth random relief at a ~2 cm scale: pits and ridges the size of the 4 cm ball."""
    from scipy.ndimage import gaussian_filter

    h = gaussian_filter(np.random.default_rng(11).standard_normal((301, 301)), 8)
    np.savez(path, heights=0.012 * (h - h.min()) / np.ptp(h), cell_size=1e-3)
    return path


@pytest.mark.parametrize("terrain", ["natural", "rough"])
def test_retract_stays_under_its_force_bound(terrain: str, tmp_path: Path) -> None:
    """Lifting a foot that slid into a pit straight up on the position loops pulled 166-275 N (ten times
    F_zmax); along the contact normal under the bound, every retract of the session stays below it."""
    from rig.experiment import parse_footholds, probe_session
    from rig.session import apply_overrides

    name = str(_rough_terrain(tmp_path / "rough.npz")) if terrain == "rough" else terrain
    cfg = apply_overrides(RigConfig.load("virtual"), terrain=name)
    log = tmp_path / "s.mcap"
    summary, results = probe_session(cfg, parse_footholds("grid:3x3"), log, scan_frames=2, progress=False)
    bound = 2 * 25.0
    print(f"{terrain}: max retract |F| {summary['max_retract_force_n']} N (bound {bound:g}), slip impacts up to "
          f"{summary['max_slip_impact_force_n']} N; outcomes {summary['outcomes']}")
    assert 0 < summary["max_retract_force_n"] < bound
    assert not [r.reason for r in results if "retract" in r.reason]
    with Log.open(log) as lg:
        result_events = [e for e in lg.events() if e.kind == ProbeEvent.RESULT]
        assert len(result_events) == 9 and all(e.retract_force_bound == bound for e in result_events)
        assert max(e.retract_force_max for e in result_events) == pytest.approx(summary["max_retract_force_n"],
                                                                                 abs=0.01)


def test_retract_bound_is_at_most_twice_the_probe_force() -> None:
    from pydantic import ValidationError

    from contract.probemaths import ProbeProtocol

    assert ProbeProtocol().retract_bound_n == 50.0 and ProbeProtocol(fz_max_n=10).retract_bound_n == 20.0
    with pytest.raises(ValidationError, match="retract_force_limit_n"):
        ProbeProtocol(fz_max_n=25.0, retract_force_limit_n=60.0)


def test_the_probers_frames_keep_their_window_in_stamp_order() -> None:
    """`rig.probe._Track`: the frames of the last `keep_ns` (past its first capacity, so it moves and grows), a
    frame stamped before the newest left out, and the views between two stamps the ones a list would give."""
    from rig.probe import _Track

    track = _Track(keep_ns=50_000_000, capacity=4)
    stamps = [5_000_000 * k for k in range(40)]
    for k, t in enumerate(stamps):
        track.append(t, np.array([k, -k, 0.5 * k], dtype=float))
        if k == 20:
            track.append(t - 1, np.zeros(3))  # overtaken on the way: not taken
    kept = [t for t in stamps if stamps[-1] - t <= 50_000_000]
    times, points = track.between(0, None)
    assert times.tolist() == kept and points[:, 0].tolist() == [t / 5_000_000 for t in kept]
    times, _ = track.between(kept[2], kept[5], after=True)
    assert times.tolist() == kept[3:6] and track.newest() == stamps[-1]


def test_the_tare_refuses_a_moving_leg_by_its_pose_not_by_a_speed_spike() -> None:
    """A leg held at home with the position loops' ripple (0.05 rad/s at 5 Hz) and one late TPDO's jump passes;
    a leg turning at 0.5 rad/s through the tare's 100 ticks does not."""
    from contract.leg import HOME
    from rig.kinematics import LegKinematics
    from rig.rig import TARE_MOTION_N, tare_motion

    kin = LegKinematics()
    t = np.arange(100) * 1e-3
    ripple = HOME + np.outer(0.05 / (2 * np.pi * 5) * np.sin(2 * np.pi * 5 * t), [0.0, 1.0, 1.0])
    ripple[40] = ripple[38]  # a TPDO two ticks late: the speed reads 0 then 2x
    assert tare_motion(kin, ripple, ripple[-1]) < 0.2 * TARE_MOTION_N
    moving = HOME + np.outer(0.5 * t, [0.0, 1.0, 0.0])
    assert tare_motion(kin, moving, moving[-1]) > 1.5 * TARE_MOTION_N
