"""From a recorded session to predictions: DEM, offline labels, near-to-far, rerun replay (issue #6).

One small session is recorded on the virtual rig for the whole module: a scan and 16 probes on a terrain
made for the test, flat where x < 0 and a 25° incline where x > 0, so that geometry decides μ_F.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.dem import (
    Dem,
    DemParams,
    dem_error,
    dem_from_log,
    fill_small_holes,
    foot_surface,
    ground_truth,
    remove_spikes,
)
from analysis.features import foothold_features
from analysis.labels import label_log, read_labels, write_labels
from analysis.predict import run
from analysis.prediction import PredictParams
from analysis.replay import replay
from contract.contact import capacity_one_contact, sweep_label
from contract.errors import LogError, TruncatedLogError
from logformat.reader import Log
from rig.config import RigConfig, SimConfig
from rig.experiment import parse_footholds, probe_session
from tests.conftest import REPO, run_cli

SLOPE_DEG = 25.0


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("pipeline")
    c = (np.arange(301) - 150) * 1e-3
    X, _ = np.meshgrid(c, c)
    terrain = folder / "flat_and_slope.npz"
    np.savez(terrain, heights=np.tan(np.radians(SLOPE_DEG)) * np.maximum(X, 0.0), cell_size=1e-3)
    log = folder / "session.mcap"
    cfg = RigConfig(sim=SimConfig(terrain=str(terrain), friction=0.8))
    probe_session(cfg, parse_footholds("grid:4x4"), log, scan_frames=10, progress=False)
    return log


def test_dem_matches_the_ground_truth(session: Path) -> None:
    dem = dem_from_log(session)
    with Log.open(session) as log:
        truth = ground_truth(log)
    assert truth is not None
    xy = np.array([[-0.1, -0.1], [0.1, 0.1]])
    err = dem_error(dem, truth, xy)
    # The Kinect model at 0.75 m: sigma 1.4 mm and 1.6 mm disparity steps per frame; 10 fused frames leave
    # ~0.4 mm on smooth ground (measured 0.34 mm on the blocks' faces). The bound leaves room for the kink.
    assert err["rmse_m"] < 1.0e-3, err
    assert err["coverage_probed"] > 0.99, err
    # the simulated camera pose is exact, so ICP has nothing to correct across the slope and in height;
    # along y this terrain has no feature at all, and ICP may slide there freely (measured: 4 mm)
    tx, _, tz = err["icp"]["translation_mm"]
    assert abs(tx) < 1.0 and abs(tz) < 1.0, err["icp"]
    assert err["rmse_unaligned_m"] < 1.0e-3, err
    assert dem.info["frames"] == 10


def test_dem_cli_writes_a_loadable_map(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "dem.npz"
    proc = run_cli("dem", str(session), "-o", str(out), "--png", "--json", check=True)
    assert '"rmse_m"' in proc.stdout
    dem = Dem.load(out)
    assert dem.shape == (301, 301) and dem.cell_size == pytest.approx(1e-3)
    assert (tmp_path / "dem.png").stat().st_size > 10_000
    x, y = dem.axes()
    assert x[0] == pytest.approx(-0.15) and y[-1] == pytest.approx(0.15)


def test_dem_filters() -> None:
    params = DemParams(max_fill_width_m=0.004)
    h = np.zeros((60, 60))
    h[:, 10] = np.nan  # a one-cell gap: filled
    h[30:45, 30:45] = np.nan  # a 15 mm hole: kept
    filled, mask = fill_small_holes(h, params)
    assert np.isfinite(filled[:, 10]).all() and mask[:, 10].all()
    assert np.isnan(filled[33:42, 33:42]).all()
    spiky = np.zeros((20, 20))
    spiky[5, 5] = 0.05
    assert np.isnan(remove_spikes(spiky, params)[5, 5]) and np.isfinite(remove_spikes(spiky, params)[6, 6])


def test_foot_surface_is_where_the_ball_rests() -> None:
    R, c = 0.02, 1e-3
    x = np.arange(200) * c
    alpha = np.radians(25)
    slope = Dem(np.tile(x * np.tan(alpha), (120, 1)), c, (0.0, 0.0))
    foot = foot_surface(slope, R).heights
    inner = foot[30:90, 30:170]
    assert np.isnan(foot[:, :20]).all() and np.isnan(foot[:20]).all()  # the footprint leaves the DEM
    # on a plane the ball touches one point: same slope, lifted by R (1/cos α - 1)
    np.testing.assert_allclose(np.diff(inner, axis=1), np.tan(alpha) * c, rtol=0.02)
    np.testing.assert_allclose(inner - slope.heights[30:90, 30:170], R * (1 / np.cos(alpha) - 1), atol=2e-4)
    # a groove narrower than the ball is bridged: it dips by R - sqrt(R^2 - 5^2 mm^2) only
    grooved = Dem(np.zeros((100, 100)), c, (0.0, 0.0))
    grooved.heights[:, 45:55] = -0.01
    dip = -np.nanmin(foot_surface(grooved, R).heights)
    assert dip == pytest.approx(R - np.sqrt(R ** 2 - 0.005 ** 2), abs=3e-4)
    # a hole is unknown itself and does not hold the ball up: a pillar seen only at its rim still does
    holed = Dem(np.zeros((100, 100)), c, (0.0, 0.0))
    holed.heights[45:56, 45:56] = 0.01
    holed.heights[48:53, 48:53] = np.nan
    foot = foot_surface(holed, R).heights
    assert np.isnan(foot[48:53, 48:53]).all() and np.isfinite(foot[20:80, 20:48]).all()
    assert foot[50, 44] == pytest.approx(0.01 - (R - np.sqrt(R ** 2 - 0.001 ** 2)), abs=1e-4)


def test_nan_in_a_dem_gives_no_features_for_that_foothold() -> None:
    dem = Dem(np.zeros((100, 100)), 1e-3, (0.0, 0.0))
    dem.heights[50, 50] = np.nan
    X, _ = foothold_features(dem.patches(np.array([[0.05, 0.05], [0.02, 0.02]])))
    assert np.isnan(X[0]).all() and np.isfinite(X[1]).all()


def test_bad_dem_file_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    np.savez(bad, something=np.zeros(3))
    with pytest.raises(LogError, match="is not a DEM: it has no heights"):
        Dem.load(bad)


def test_offline_labels_equal_the_online_ones(session: Path, tmp_path: Path) -> None:
    labels, summary = label_log(session)
    assert len(labels) == 16 and summary["disagreements"] == [], summary["disagreements"]
    for lb in labels:
        assert lb.outcome == lb.online_outcome
        if lb.outcome in ("slipped", "held"):
            assert lb.mu_f == pytest.approx(lb.online_mu_f, abs=0.03)
    flat = [lb.mu_f for lb in labels if lb.target_x < 0 and lb.outcome == "slipped"]
    slope = [lb.mu_f for lb in labels if lb.target_x > 0 and lb.outcome == "slipped"]
    assert np.median(flat) > np.median(slope) + 0.3  # the physics, not the bookkeeping
    out = write_labels(labels, tmp_path / "labels.parquet")
    back = read_labels(out)
    assert [b.probe_id for b in back] == [lb.probe_id for lb in labels]
    assert back[0].target_x == pytest.approx(labels[0].target_x)


def test_label_cli(session: Path, tmp_path: Path) -> None:
    proc = run_cli("label", str(session), "-o", str(tmp_path / "l.parquet"), "--json", check=True)
    assert '"agree": 16' in proc.stdout


def test_prediction_beats_the_global_mean(session: Path) -> None:
    prediction, _ = run([session], session, PredictParams(ks=tuple(range(2, 7))))
    assert prediction.n_train + prediction.n_test >= 14
    assert prediction.mae < 0.6 * prediction.global_mean_mae, prediction.as_dict()
    assert prediction.mu_map is not None and prediction.mu_map.shape == (301, 301)
    # the map: flat ground predicted more robust than the slope
    X, _ = np.meshgrid(*prediction.dem.axes())
    flat = np.nanmedian(prediction.mu_map[(X < -0.03) & (X > -0.12)])
    slope = np.nanmedian(prediction.mu_map[(X > 0.03) & (X < 0.12)])
    assert flat > slope + 0.3


def test_predict_cli_json(session: Path, tmp_path: Path) -> None:
    import json

    out = tmp_path / "p.npz"
    proc = run_cli("predict", "--train", str(session), "--target", str(session), "--k", "2", "-o", str(out),
                   "--json", check=True)
    d = json.loads(proc.stdout)
    assert {"k", "k_rule", "mae", "unknown_fraction", "n_train", "n_test", "sweep", "baseline"} <= set(d)
    assert d["k"] == 2 and d["k_rule"] == "given" and d["baseline"]["name"].startswith("knn")
    with np.load(out) as p:
        assert p["mu_map"].shape == p["unknown"].shape == (301, 301)
    assert out.with_suffix(".png").exists()


def test_predict_every_model(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "all.npz"
    proc = run_cli("predict", "--train", str(session), "--target", str(session), "--k", "3", "--model", "all",
                   "-o", str(out), "--json", check=True)
    d = json.loads(proc.stdout)
    models = {m["name"]: m for m in d["models"]}
    assert list(models) == ["cluster", "knn", "physics", "hybrid", "oracle", "forward", "forward_oracle"]
    for m in models.values():
        assert {"name", "mae", "unknown_fraction", "n_test"} <= set(m) and m["n_test"] == d["n_test"] > 0
        assert 0 <= m["mae"] < d["global_mean_mae"] * 1.5
    assert models["cluster"]["mae"] == d["mae"]  # today's fields are the cluster method's
    for name, m in models.items():  # every tested foothold a value (the model's or its fallback's) and an interval
        iv = m["interval"]
        # 9 labels or more say a finite 90% half-width ((n + 1) 0.9 <= n); fewer say nothing (JSON null: inf)
        assert iv["coverage"] == 0.9 and (iv["half_width"] is None) == (iv["n_cv"] < 9)
        assert iv["half_width"] is None or iv["half_width"] > 0
        assert m["fallback"]["model"] == "physics" and m["mae_with_fallback"] is not None
        with np.load(out) as p:
            filled, lower, upper = (p[f"test_{k}_{name}"] for k in ("filled", "lower", "upper"))
            own, ids = p[f"test_pred_{name}"], list(p["test_ids"])
        assert np.isfinite(filled).all() and (lower <= filled).all() and (filled <= upper).all() and (lower >= 0).all()
        fell_back = [i for i, v in zip(ids, own, strict=True) if not np.isfinite(v)]
        assert sorted(m["fallback"]["footholds"] + m["fallback"]["mean"]) == sorted(fell_back)
    assert 0.3 < models["physics"]["friction"] < 2.0
    assert models["hybrid"]["correction"] in ("none", "cluster", "gbm", "forward", "near_to_far",
                                                  "forward+physics", "forward+cluster")
    assert models["forward"]["friction"] == pytest.approx(0.8, abs=0.05)  # the sweep and contacts: no bias left
    scale = d["contact_scale"]  # the forward models' contacts, at the scale cross-validation chose, recorded
    assert scale["chosen_by"] == "cross_validation" and [scale["cell_m"], scale["tolerance_m"]] in scale["scales"]
    chosen = scale["cv_mae"][scale["scales"].index([scale["cell_m"], scale["tolerance_m"]])]
    assert chosen == min(v for v in scale["cv_mae"] if v is not None)
    # the session's terrain is flat for x < 0 and a 25° slope for x > 0
    with np.load(out) as p:
        for name in ("knn", "physics", "hybrid", "oracle", "forward", "forward_oracle"):
            assert p[f"mu_map_{name}"].shape == (301, 301)
        phys, oracle, forward = p["mu_map_physics"], p["mu_map_oracle"], p["mu_map_forward_oracle"]
    X, _ = np.meshgrid(np.arange(301), np.arange(301))
    flat, slope = (X > 40) & (X < 120), (X > 180) & (X < 260)
    assert np.nanmedian(oracle[flat]) == pytest.approx(0.8, abs=0.02)  # tan(atan 0.8 - 0) on the flat half
    assert np.nanmedian(oracle[slope]) == pytest.approx(np.tan(np.arctan(0.8) - np.radians(SLOPE_DEG)), abs=0.03)
    assert np.nanmedian(phys[slope]) < np.nanmedian(phys[flat]) - 0.3  # the DEM's slope, the fitted friction
    # the forward oracle: the protocol's sweep on each plane, a little above the planar formula on the slope
    a = np.radians(SLOPE_DEG)
    theta = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    swept = sweep_label(capacity_one_contact(np.array([-np.sin(a), 0.0, np.cos(a)]), 0.8, theta), 0.25, 5.0, 0.0,
                        1.2)[0]
    assert np.nanmedian(forward[flat]) == pytest.approx(0.8, abs=0.01)
    assert np.nanmedian(forward[slope]) == pytest.approx(swept, abs=0.03) and swept > np.tan(np.arctan(0.8) - a)


def test_unknown_model_is_refused(session: Path, tmp_path: Path) -> None:
    proc = run_cli("predict", "--train", str(session), "--target", str(session), "--model", "forest",
                   "-o", str(tmp_path / "p.npz"))
    assert proc.returncode == 2 and "forest" in proc.stderr and not (tmp_path / "p.npz").exists()


def test_predict_on_a_dem_target(session: Path, tmp_path: Path) -> None:
    dem = tmp_path / "dem.npz"
    run_cli("dem", str(session), "-o", str(dem), check=True)
    proc = run_cli("predict", "--train", str(session), "--target", str(dem), "--k", "2", "-o",
                   str(tmp_path / "p.npz"), "--json", check=True)
    d = json.loads(proc.stdout)
    assert d["n_test"] == 0 and d["k"] == 2  # a DEM has no probes to test: only the map
    with np.load(dem) as terrain, np.load(tmp_path / "p.npz") as p:
        mu, unknown = p["mu_map"], p["unknown"]
        assert mu.shape == terrain["heights"].shape
        assert np.array_equal(unknown, ~np.isfinite(mu)) and 0.1 < np.mean(~unknown) <= 1
        values = np.unique(mu[~unknown])  # every known cell carries its cluster's label (float32 in the file)
        assert np.abs(values[:, None] - np.asarray(d["cluster_mu"])[None]).min(axis=1).max() < 1e-6


def test_truncated_log_is_a_clear_error_then_recover_works(session: Path, tmp_path: Path) -> None:
    data = session.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(TruncatedLogError, match="recover"):
        Log.open(cut)
    proc = run_cli("label", str(cut), "-o", str(tmp_path / "x.parquet"))
    assert proc.returncode == 2 and "footprobe recover" in proc.stderr and "Traceback" not in proc.stderr
    fixed = tmp_path / "fixed.mcap"
    run_cli("recover", str(cut), "-o", str(fixed), check=True)
    labels, _ = label_log(fixed)
    assert 1 <= len(labels) < 16
    # the probe the cut went through is kept, as incomplete, not dropped; the ones before it are whole
    assert labels[-1].outcome == "incomplete"
    assert all(lb.outcome in ("slipped", "held", "slipped_normal", "aborted") for lb in labels[:-1])


def test_replay_writes_a_recording_with_the_blueprinted_entities(session: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rrd = replay(session, save=tmp_path / "s.rrd")
    comps: dict[str, set[str]] = {}
    for col in RrdReader(str(rrd)).store().schema().component_columns():
        comps.setdefault(col.entity_path, set()).add(col.component)
    assert {"EncodedDepthImage:blob", "EncodedDepthImage:meter"} <= comps["/world/depth_camera/depth"]
    assert {"Pinhole:image_from_camera", "Transform3D:translation"} <= comps["/world/depth_camera"]
    assert "LineStrips3D:strips" in comps["/world/leg/links"]
    assert "Arrows3D:vectors" in comps["/world/leg/contact_force"]
    assert "Arrows3D:vectors" in comps["/world/leg/commanded_force"]
    assert "Points3D:colors" in comps["/world/probes"]
    assert "Mesh3D:triangle_indices" in comps["/world/dem/mesh"]
    assert "Scalars:scalars" in comps["/plots/force"]
    assert "Points3D:positions" in comps["/world/tracker/markers"]


def _plotted(rrd: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """The times (ns) and values of one plot in a saved recording, as the viewer reads them."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    batches = [c.to_record_batch() for c in RrdReader(str(rrd)).store().stream().to_chunks()
               if c.entity_path == entity and not c.is_static]
    table = pa.Table.from_batches(batches) if batches else None
    assert table is not None and table.num_rows, f"{rrd} has no {entity}"
    t = table.column("time").cast(pa.int64()).to_numpy()
    v = np.array(table.column("Scalars:scalars").to_pylist(), dtype=float)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def test_the_replay_plots_at_display_rate_and_keeps_every_peak(session: Path, tmp_path: Path) -> None:
    """Default: at most 100 rows/s per plot, a tenth of the bytes, and every probe's extremes (the peak normal
    force, the largest tangential force, the joints' ranges) are values the plot shows; --full-rate: every
    sample."""
    from contract.leg import JOINTS

    display = replay(session, save=tmp_path / "display.rrd")
    full = run_cli("replay", str(session), "--save", str(tmp_path / "full.rrd"), "--full-rate", check=True)
    assert "Traceback" not in full.stderr
    assert display is not None and display.stat().st_size * 4 < (tmp_path / "full.rrd").stat().st_size
    with Log.open(session) as log:
        ft = log.series("/ft/wrench", ("fx", "fy", "fz"))
        st = log.series("/drives/state", ("joint", "position", "torque"))
        probes = [(lb.t_start_ns, lb.t_end_ns) for lb in label_log(session)[0]]
    logged = np.stack([ft["fx"], ft["fy"], ft["fz"]], axis=-1)
    t_full, v_full = _plotted(tmp_path / "full.rrd", "/plots/force")
    assert np.array_equal(t_full, ft["t_ns"]) and np.array_equal(v_full, logged)
    t, v = _plotted(display, "/plots/force")
    seconds = (ft["t_ns"][-1] - ft["t_ns"][0]) * 1e-9
    assert len(t) <= 100 * seconds + 2 and len(t) * 5 < len(t_full)
    bin_ns = 20_000_000  # two rows per 20 ms
    lo, hi = np.searchsorted(ft["t_ns"], t - bin_ns), np.searchsorted(ft["t_ns"], t + bin_ns, side="right")
    for row, (a, b) in enumerate(zip(lo, hi, strict=True)):  # every value shown is one the series had, then
        assert (logged[a:b] == v[row]).any(axis=0).all(), (t[row], v[row])
    for start, end in probes:  # so no probe's extreme is lost: the plot reaches it, within a bin of the probe
        inside = (ft["t_ns"] >= start) & (ft["t_ns"] <= end)
        shown = (t >= start - bin_ns) & (t <= end + bin_ns)
        assert (v[shown].max(axis=0) >= logged[inside].max(axis=0)).all(), start
        assert (v[shown].min(axis=0) <= logged[inside].min(axis=0)).all(), start
    for j in JOINTS:
        _, pos = _plotted(display, f"/plots/joints/{j}/position")
        m = st["joint"].astype(str) == j
        assert pos.max() == st["position"][m].max() and pos.min() == st["position"][m].min()


def test_a_coarser_depth_image_projects_to_the_same_points() -> None:
    """The display-rate replay draws every n-th depth pixel: with its intrinsics, each lands where it did."""
    from analysis.replay import _every
    from contract.pinhole import back_project

    rng = np.random.default_rng(3)
    depth = rng.uniform(0.4, 0.9, (48, 64))
    K = np.array([[61.0, 0, 31.7], [0, 59.0, 24.2], [0, 0, 1]])
    T = np.eye(4)
    T[:3, 3] = (0.1, -0.2, 0.6)
    for step in (2, 4):
        coarse, K2 = _every(depth, K, step)
        assert np.allclose(back_project(coarse, K2, T), back_project(depth, K, T)[::step, ::step])


def _listening(port: int) -> list[str]:
    """Local addresses listening on `port` (IPv4), from /proc/net/tcp."""
    out = []
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        ip_hex, port_hex = local.split(":")
        if state == "0A" and int(port_hex, 16) == port:
            out.append(socket.inet_ntoa(bytes.fromhex(ip_hex)[::-1]))
    return out


def test_replay_serves_on_localhost_only(session: Path, tmp_path: Path) -> None:
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    exe = Path(sys.executable).with_name("footprobe")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "footprobe"]
    proc = subprocess.Popen([*cmd, "replay", str(session), "--save", str(tmp_path / "r.rrd"), "--serve",
                             "--web-port", str(port)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, cwd=REPO)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _listening(port) and proc.poll() is None:
            time.sleep(0.5)
        assert _listening(port) == ["127.0.0.1"], proc.stderr.read() if proc.poll() is not None else ""
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        with contextlib.suppress(ProcessLookupError):  # nothing of the viewer may outlive the command
            os.killpg(proc.pid, signal.SIGKILL)
