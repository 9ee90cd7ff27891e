"""Active exploration: candidates, the strategies, the explorer's learning curve and stopping rule (on a
synthetic DEM with physics labels), then `footprobe explore` on the virtual rig, its log and replay, the
comparison, and the hardware-mode path against a `footprobe twin` process."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from analysis.candidates import ExploreParams, candidate_set, holdout_points
from analysis.choices import STRATEGIES
from analysis.dem import Dem, foot_surface
from analysis.exploration import Explorer, true_map
from analysis.footholds import Truth
from analysis.predictors import PhysicsModel, fit_friction, predict_on
from analysis.strategies import (
    CoverageStrategy,
    ExploreState,
    NoCandidateError,
    UncertaintyStrategy,
    friction_bootstrap,
    make_strategy,
)
from contract.probemaths import planar_mu_f
from logformat.reader import Log
from rig.config import RigConfig
from rig.experiment import parse_footholds
from rig.session import twin_process
from tests.conftest import PATIENT, hardware_toml, run_cli

FRICTION = 0.7


def wavy_dem() -> Dem:
    """Hills of ±20 mm, 12 by 9 cm across, on 1 mm cells over ±0.15 m."""
    u = np.arange(-0.15, 0.1505, 0.001)
    X, Y = np.meshgrid(u, u)
    h = 0.02 * np.sin(2 * np.pi * X / 0.12) * np.cos(2 * np.pi * Y / 0.09)
    return Dem(h, 0.001, (-0.15, -0.15))


@pytest.fixture(scope="module")
def candidates() -> object:
    dem = wavy_dem()
    return candidate_set(dem, ExploreParams(spacing_m=0.01, budget=16), Truth(FRICTION, foot_surface(dem), dem))


def label(c: object, index: int, rng: np.random.Generator) -> float:
    """What the probe would measure there: the forward oracle (the true friction where the ball rests, the
    protocol's sweep), the learning curve's ground truth, and noise."""
    return float(true_map(c.footholds)[index] + rng.normal(0, 0.02))


def explore(c: object, params: ExploreParams, seed: int = 0) -> Explorer:
    ex, rng = Explorer(c, params), np.random.default_rng(seed)
    while not ex.done:
        try:
            choice = ex.choose()
        except NoCandidateError:
            break
        ex.observe(choice.index, label(c, choice.index, rng))
    return ex


def test_candidates_are_reachable_complete_and_the_grid_is_todays(candidates: object) -> None:
    c = candidates
    assert np.all(np.abs(c.xy) <= 0.10 + 1e-9)
    assert c.footholds.complete.all() and np.isfinite(c.footholds.slope).all() and np.isfinite(c.z).all()
    assert c.on_map.sum() == 21 * 21  # the 1 cm lattice: every patch lies inside the DEM
    today = parse_footholds("grid:4x4")
    assert np.allclose(c.xy[c.grid_order], [(f.x, f.y) for f in today])  # the same points, in the same order
    # z: the foot surface, at or above the terrain under the ball's centre
    assert np.all(c.z >= 0.02 * np.sin(2 * np.pi * c.xy[:, 0] / 0.12) * np.cos(2 * np.pi * c.xy[:, 1] / 0.09) - 2e-3)


def test_candidates_with_holes_in_their_patch_are_left_out() -> None:
    dem = wavy_dem()
    dem.heights[140:160, 140:160] = np.nan  # a hole at the centre
    c = candidate_set(dem, ExploreParams(spacing_m=0.01))
    assert not np.any(np.all(np.abs(c.xy) < 0.005, axis=1))  # (0, 0) has the hole in its patch
    assert len(c) < 21 * 21 + 49
    dem.heights[:] = np.nan
    with pytest.raises(ValueError, match="complete foot patch"):
        candidate_set(dem, ExploreParams())


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_every_strategy_keeps_a_foot_radius_from_earlier_probes(candidates: object, strategy: str) -> None:
    ex = explore(candidates, ExploreParams(spacing_m=0.01, budget=16, strategy=strategy))
    xy = candidates.xy[ex.state.probed]
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    assert len(ex.state.probed) == 16 and d[np.triu_indices(len(xy), 1)].min() >= 0.02 - 1e-9
    assert ex.stop_reason.startswith("the budget")


def test_grid_probes_in_todays_order(candidates: object) -> None:
    ex = explore(candidates, ExploreParams(spacing_m=0.01, budget=16, strategy="grid"))
    assert ex.state.probed == list(candidates.grid_order)


def test_coverage_labels_every_cluster_before_any_twice(candidates: object) -> None:
    params = ExploreParams(spacing_m=0.01, budget=16, coverage_k=6)
    state = ExploreState(candidates, params, rng=np.random.default_rng(0))
    strategy = CoverageStrategy()
    seen = []
    for _ in range(6):
        choice = strategy.choose(state)
        state.probed.append(choice.index)
        state.mu.append(0.5)
        seen.append(int(strategy._labels[choice.index]))
    assert sorted(seen) == list(range(6))


def test_uncertainty_chooses_the_largest_bootstrap_spread(candidates: object) -> None:
    params = ExploreParams(spacing_m=0.01, budget=16, strategy="uncertainty")
    ex = explore(candidates, params.model_copy(update={"budget": 5}))
    strategy = UncertaintyStrategy()
    state = ex.state
    state.rng = np.random.default_rng(1)
    spread = strategy.scores(state)
    state.rng = np.random.default_rng(1)
    choice = strategy.choose(state)
    ok = state.available() & candidates.on_map
    assert choice.score == pytest.approx(spread[ok].max()) and ok[choice.index]


def test_friction_bootstrap_is_the_friction_fit_of_each_resample() -> None:
    rng = np.random.default_rng(0)
    alpha = np.radians(rng.uniform(0, 35, 40))
    mu = planar_mu_f(0.8, alpha) + rng.normal(0, 0.03, 40)
    counts = rng.multinomial(40, np.full(40, 1 / 40), size=5)
    got = friction_bootstrap(alpha, mu, counts)
    for b in range(5):
        take = np.repeat(np.arange(40), counts[b])
        assert np.arctan(got[b]) == pytest.approx(np.arctan(fit_friction(alpha[take], mu[take])), abs=1.5e-3)


def test_the_forward_models_bootstrap_is_the_grid_fit_of_each_resample() -> None:
    """The forward model's bootstrap looks its μ_F up in rows and columns computed once: each resample's map is
    the forward model's at the grid friction a refit on that resample starts from."""
    from analysis.forward import forward_mu_f, forward_table
    from analysis.predictors import friction_grid, grid_friction
    from analysis.strategies import bootstrap_predictions

    dem = wavy_dem()
    params = ExploreParams(spacing_m=0.02, budget=6, strategy="uncertainty", model="forward")
    c = candidate_set(dem, params, Truth(FRICTION, foot_surface(dem), dem))
    state = explore(c, params).state
    state.rng = np.random.default_rng(4)
    got = bootstrap_predictions(state)
    state.rng = np.random.default_rng(4)
    np.testing.assert_array_equal(bootstrap_predictions(state), got)  # the second from the look-ups alone
    idx = np.array(state.probed)
    counts = np.random.default_rng(4).multinomial(len(idx), np.full(len(idx), 1 / len(idx)), size=params.bootstrap)
    grid, fh = friction_grid(state.model.mu_range), c.footholds
    assert got.shape == (params.bootstrap, len(c)) and np.isfinite(got[:, np.isfinite(fh.contacts[:, 0, 2])]).all()
    for b in range(params.bootstrap):
        take = np.repeat(idx, counts[b])
        mu = np.repeat(np.array(state.mu), counts[b])
        k = grid_friction(forward_table(fh.contacts[take], grid[None], fh.protocol, fh.period_s), mu)
        np.testing.assert_array_equal(got[b], forward_mu_f(fh.contacts, grid[k], fh.protocol, fh.period_s))
    assert len(np.unique(got[:, 0])) > 1  # the resamples differ
    # the explorer's refit, from its look-ups, is the forward model's fit
    from analysis.predictors import ForwardModel, fit_on
    plain = fit_on(ForwardModel(protocol=fh.protocol, period_s=fh.period_s), state.training())
    assert state.model.friction_ == plain.friction_


def test_the_curve_falls_to_the_oracle_and_the_map_change_rule_stops_early(candidates: object) -> None:
    ex = explore(candidates, ExploreParams(spacing_m=0.01, budget=40, strategy="random", model="physics"))
    maes = [p.mae for p in ex.curve]
    # one label fits nothing; the physics then converges, to its own limit against the true map (the forward
    # oracle: the planar formula misses what the sweep reads on the slopes, 0.036 here)
    assert np.isnan(maes[0]) and maes[-1] < 0.05 < maes[1] and maes[-1] < 0.5 * maes[1]
    assert isinstance(ex.state.model, PhysicsModel) and ex.state.model.friction_ == pytest.approx(FRICTION, abs=0.05)
    early = explore(candidates, ExploreParams(spacing_m=0.01, budget=40, strategy="random", stop="map_change",
                                              stop_tolerance=0.01, stop_window=3, model="physics"))
    assert 10 <= len(early.state.probed) < 40 and "moved less than" in early.stop_reason
    assert all(p.map_change < 0.01 for p in early.curve[-3:])


def test_auto_explores_with_the_mean_where_labels_lie_between_the_models() -> None:
    """Labels half way between the physics and the forward model (each off by its own error): the mean cross-
    validates best, predicts, and its bootstrap resamples both models alike."""
    from analysis.forward import forward_mu_f
    from analysis.hybrid import BLEND
    from analysis.strategies import ExploreAuto, bootstrap_predictions

    c = candidate_set(wavy_dem(), ExploreParams(spacing_m=0.01))
    fh, rng = c.footholds, np.random.default_rng(2)
    physics = planar_mu_f(FRICTION, fh.slope)
    forward = forward_mu_f(fh.contacts, FRICTION, fh.protocol, fh.period_s)
    mean = 0.5 * (np.where(np.isfinite(forward), forward, physics) + physics)
    ex = Explorer(c, ExploreParams(spacing_m=0.01, budget=20, strategy="spread"))
    while not ex.done:
        choice = ex.choose()
        ex.observe(choice.index, float(mean[choice.index] + rng.normal(0, 0.005)))
    model = ex.state.model
    assert isinstance(model, ExploreAuto) and model.choice_ == BLEND and model.chosen is model
    assert model.cv_mae_[BLEND] < min(model.cv_mae_["physics"], model.cv_mae_["forward"])
    pred = predict_on(model, fh)
    assert np.nanmean(np.abs(pred - mean)) < 0.5 * min(np.nanmean(np.abs(pred - physics)),
                                                      np.nanmean(np.abs(pred - forward)))
    boot = bootstrap_predictions(ex.state)
    assert np.isfinite(boot).all() and len(np.unique(boot[:, 0])) > 1


@pytest.mark.parametrize(("truth", "other"), [("physics", "forward"), ("forward", "physics")])
def test_auto_explores_with_the_model_that_cross_validates_better(truth: str, other: str) -> None:
    """explore's default model refits the physics and the forward model and predicts with the one whose
    cross-validation on the labels so far is better: labels that follow the one are predicted by it."""
    from analysis.forward import forward_mu_f
    from analysis.strategies import ExploreAuto, bootstrap_predictions

    c = candidate_set(wavy_dem(), ExploreParams(spacing_m=0.01))
    fh, rng = c.footholds, np.random.default_rng(1)
    exact = {"physics": planar_mu_f(FRICTION, fh.slope), "forward": forward_mu_f(fh.contacts, FRICTION, fh.protocol,
                                                                                 fh.period_s)}
    assert np.nanmean(np.abs(exact["physics"] - exact["forward"])) > 0.03  # the two models disagree here
    ex = Explorer(c, ExploreParams(spacing_m=0.01, budget=20, strategy="spread"))
    while not ex.done:
        choice = ex.choose()
        ex.observe(choice.index, float(exact[truth][choice.index] + rng.normal(0, 0.01)))
    model = ex.state.model
    assert isinstance(model, ExploreAuto) and model.choice_ == truth
    assert model.cv_mae_[truth] < model.cv_mae_[other]
    assert model.chosen.friction_ == pytest.approx(FRICTION, abs=0.03)
    pred = predict_on(model, fh)
    assert np.nanmean(np.abs(pred - exact[truth])) < 0.5 * np.nanmean(np.abs(pred - exact[other]))
    assert np.isfinite(pred).all()  # where the forward model places no ball, the physics predicts
    assert np.isfinite(bootstrap_predictions(ex.state)[:, np.isfinite(exact[truth])]).all()
    # its interval: the conformal quantile of the CV residuals, none with too few, and it covers the map it learnt
    assert ex.curve[5].interval == np.inf and len(model.cv_residuals_) == 20
    half = ex.curve[-1].interval
    assert half == np.sort(np.abs(model.cv_residuals_))[18]  # the ceil(21 x 0.9) = 19th of 20
    assert np.mean(np.abs(pred - exact[truth]) <= half) > 0.85


def test_without_a_ground_truth_the_curve_is_cross_validated() -> None:
    c = candidate_set(wavy_dem(), ExploreParams(spacing_m=0.01))
    rng = np.random.default_rng(0)
    ex = Explorer(c, ExploreParams(spacing_m=0.01, budget=12, strategy="coverage"))
    dem = wavy_dem()
    truth_slope = candidate_set(dem, ExploreParams(spacing_m=0.01), Truth(FRICTION, foot_surface(dem), dem))
    while not ex.done:
        choice = ex.choose()
        ex.observe(choice.index, float(planar_mu_f(FRICTION, truth_slope.footholds.true_slope[choice.index])
                                       + rng.normal(0, 0.02)))
    assert not ex.has_truth and {p.mae_kind for p in ex.curve} == {"cross_validation"}
    assert np.isnan(ex.curve[1].mae) and 0 < ex.curve[-1].mae < 0.05  # 3 labels at least, then near the noise


def test_holdout_points_lie_between_the_grids() -> None:
    h = holdout_points(10, 0.10)
    assert len(h) == 100 and np.abs(h).max() == pytest.approx(0.09)
    assert make_strategy("spread").name == "spread"
    with pytest.raises(ValueError, match="unknown strategy"):
        make_strategy("greedy")


# -- the command, on the virtual rig --------------------------------------------------------------------
@pytest.fixture(scope="module")
def explored(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    log = tmp_path_factory.mktemp("explore") / "explore.mcap"
    proc = run_cli("explore", "--terrain", "natural", "--budget", "20", "--holdout", "2", "-o", str(log), "--json",
                   timeout=600)
    assert proc.returncode == 0, proc.stderr
    return log, json.loads(proc.stdout)


def test_explore_json_and_log(explored: tuple[Path, dict]) -> None:
    log, out = explored
    assert out["probes"] == 20 and out["strategy"] == "spread" and out["log"] == str(log)
    assert [c["n"] for c in out["curve"]] == list(range(1, 21)) and out["mae_kind"] == "ground_truth"
    assert out["curve"][-1]["mae"] is not None and 0 < out["curve"][-1]["mae"] < 0.3
    assert "mae_holdout" in out["curve"][-1]
    # the default model gives an interval once the 90% quantile of its CV residuals exists (9 labels)
    assert out["model"] == "auto" and out["curve"][6]["interval"] is None and out["curve"][6]["interval_covers"] is None
    last = out["curve"][-1]
    assert 0 < last["interval"] < 1 and 0 < last["interval_covers"] <= 1
    assert out["timing"]["decision_over_probe_rig"] > 0  # reported; its budget is bench_explore's
    with Log.open(log) as lg:
        choices = [m for _, _, m in lg.messages("/explore/choices")]
        progress = [m for _, _, m in lg.messages("/explore/progress")]
        results = [e for e in lg.events() if e.kind == e.RESULT]
        meta = json.loads(lg.metadata()["footprobe.explore"]["json"])
    assert [c.index for c in choices] == list(range(1, 21)) and {c.strategy for c in choices} == {"spread"}
    assert [p.probes for p in progress] == list(range(1, 21))
    assert np.isnan(progress[0].interval_half_width)  # one label: no model yet
    assert all(p.interval_half_width == np.inf for p in progress[1:7])  # too few residuals for a 90% quantile
    assert progress[-1].interval_half_width == pytest.approx(last["interval"], abs=1e-5)  # JSON: 5 decimals
    assert progress[-1].interval_covers == pytest.approx(last["interval_covers"], abs=1e-5)
    # 4 held-out probes first, then the 6 chosen ones with the chosen ids, each choice logged before its probe
    assert [e.foothold_id for e in results][4:] == [c.foothold_id for c in choices]
    assert all(c.timestamp.ToNanoseconds() <= r.timestamp.ToNanoseconds() for c, r in zip(choices, results[4:],
                                                                                          strict=True))
    assert meta["curve"] == out["curve"]


def test_explore_refuses_to_overwrite_and_replays_its_choices(explored: tuple[Path, dict], tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from analysis.replay import replay

    log, _ = explored
    before = log.stat().st_mtime_ns
    proc = run_cli("explore", "--terrain", "natural", "--budget", "2", "-o", str(log))
    assert proc.returncode == 2 and "exists" in proc.stderr and log.stat().st_mtime_ns == before
    rrd = replay(log, save=tmp_path / "explore.rrd")
    comps: dict[str, set[str]] = {}
    for col in RrdReader(str(rrd)).store().schema().component_columns():
        comps.setdefault(col.entity_path, set()).add(col.component)
    assert {"Points3D:positions", "Points3D:colors"} <= comps["/world/explore/targets"]
    assert "LineStrips3D:strips" in comps["/world/explore/path"]
    assert "Scalars:scalars" in comps["/plots/explore/mae"]
    assert "Scalars:scalars" in comps["/plots/explore/interval"]  # the 90% interval's half-width, once it has one


def test_compare_writes_every_curve_and_the_plot(tmp_path: Path) -> None:
    out = tmp_path / "cmp.mcap"
    proc = run_cli("explore", "--compare", "--strategies", "grid,coverage", "--budget", "3", "--grid-budget", "4",
                   "--terrain", "natural", "--scan-frames", "2", "-o", str(out), "--json", timeout=600)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert [s["name"] for s in d["strategies"]] == ["grid", "coverage"]
    assert [len(s["curve"]) for s in d["strategies"]] == [4, 3]
    assert Path(d["plot"]).stat().st_size > 10_000 and (tmp_path / "cmp-grid.mcap").exists()


def test_explore_never_writes_over_its_dem(tmp_path: Path) -> None:
    dem = Dem(np.zeros((301, 301)), 0.001, (-0.15, -0.15)).save(tmp_path / "flat.npz")
    before = dem.read_bytes()
    (tmp_path / "cmp-random.mcap").hardlink_to(dem)  # another name of the same file is the same file
    for args in (["-o", str(dem)], ["--compare", "--strategies", "random", "-o", str(tmp_path / "cmp.mcap")]):
        proc = run_cli("explore", "--dem", str(dem), "--budget", "2", "--force", *args)
        assert proc.returncode == 2 and "is the input" in proc.stderr, proc.stderr
        assert dem.read_bytes() == before


def test_a_rig_without_a_camera_needs_a_dem(tmp_path: Path) -> None:
    proc = run_cli("explore", "--budget", "2", "--rig", str(hardware_toml(RigConfig.load("twin"), tmp_path / "r.toml")),
                   "-o", str(tmp_path / "x.mcap"))
    assert proc.returncode == 2 and "--dem" in proc.stderr and not (tmp_path / "x.mcap").exists()


@pytest.mark.serial
def test_explore_in_hardware_mode_against_a_twin_process(tmp_path: Path) -> None:
    """A real rig without a camera: the DEM from elsewhere (here the flat terrain's), the curve cross-validated."""
    dem = Dem(np.zeros((301, 301)), 0.001, (-0.15, -0.15)).save(tmp_path / "flat.npz")
    protocol = tmp_path / "patient.toml"
    protocol.write_text(PATIENT)
    log = tmp_path / "hw.mcap"
    with twin_process(tmp_path, {"friction": 0.6}, drives={"watchdog_s": 0.2}) as twin_toml:
        rig = hardware_toml(RigConfig.load(twin_toml), tmp_path / "rig.toml")
        proc = run_cli("explore", "--rig", str(rig), "--dem", str(dem), "--budget", "4", "--strategy", "random",
                       "--protocol", str(protocol), "-o", str(log), "--json", timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["probes"] == 4 and out["mae_kind"] == "cross_validation"
    labels = [c["mu_f"] for c in out["choices"] if c["mu_f"] is not None]
    print("hardware-mode explore against the twin:", [(c["outcome"], c["mu_f"]) for c in out["choices"]])
    # the real-time twin on 2 shared cores measures 0.62-0.80 for its 0.6 away from the centre: a sanity band
    assert len(labels) >= 3 and labels == pytest.approx([0.6] * len(labels), abs=0.25), out["choices"]
    assert out["curve"][-1]["mae"] is not None and out["curve"][-1]["mae"] < 0.1  # flat: every label near 0.6
    with Log.open(log) as lg:
        assert lg.config()["mode"] == "hardware" and "terrain_ground_truth.npz" not in lg.attachment_names()
        assert len(list(lg.messages("/explore/choices"))) == 4


def test_grid_points_the_features_cannot_describe_are_still_probed_by_the_grid_only() -> None:
    dem = wavy_dem()
    # a small hole 12 mm beside the grid point (-0.1, -0.1): its patch is incomplete, the grid probes it anyway
    dem.heights[50 - 1:50 + 2, 62 - 1:62 + 2] = np.nan
    c = candidate_set(dem, ExploreParams(spacing_m=0.01, budget=16), Truth(FRICTION, foot_surface(dem), dem))
    assert len(c.grid_order) == 16 and not c.footholds.complete[c.grid_order].all()
    assert c.footholds.complete[c.on_map].all()
    for strategy in STRATEGIES:
        ex = explore(c, ExploreParams(spacing_m=0.01, budget=8, strategy=strategy))
        assert len(ex.state.probed) == 8
        if strategy != "grid":
            assert c.on_map[ex.state.probed].all()


def test_the_cluster_model_clusters_once_and_relabels_after_every_probe(candidates: object) -> None:
    params = ExploreParams(spacing_m=0.01, budget=6, strategy="uncertainty", model="cluster", cluster_k=5)
    ex, rng = Explorer(candidates, params), np.random.default_rng(0)
    estimators = []
    while not ex.done:
        choice = ex.choose()
        ex.observe(choice.index, label(candidates, choice.index, rng))
        if ex.state.model is not None:
            estimators.append(ex.state.model.estimator_)
    assert len(estimators) == 5 and all(e is estimators[0] for e in estimators)  # K-means ran once
    model, s = ex.state.model, ex.state
    clusters = model.clusters(candidates.footholds.X[s.probed])
    for k in range(5):  # each cluster's prediction is the mean label of its probed members
        members = np.array(s.mu)[clusters == k]
        assert np.isnan(model.cluster_mu_[k]) if not len(members) else model.cluster_mu_[k] == pytest.approx(
            members.mean())


def test_wall_clock_sessions_run_on_a_frozen_heap() -> None:
    """A full garbage collection of the loaded heap takes 50-120 ms, longer than a drive's watchdog: a session
    on the wall clock freezes the heap once its rig is open, so the collector never scans it inside the loop;
    one in lock-step time does not need to."""
    import gc

    from rig.config import RigConfig
    from rig.session import open_rig

    cfg = RigConfig(depth={"kind": "none"})
    gc.unfreeze()
    try:
        with open_rig(cfg):
            assert gc.get_freeze_count() == 0
        with open_rig(cfg, realtime=True):
            assert gc.get_freeze_count() > 10_000  # the loaded stack: MuJoCo's bindings, numpy, pydantic
    finally:
        gc.unfreeze()
    gc.unfreeze()


def test_explore_with_the_forward_model(tmp_path: Path) -> None:
    """`--model forward`: the contacts of every candidate on the scanned DEM, the friction refitted after each
    probe, a map from it."""
    log = tmp_path / "forward.mcap"
    proc = run_cli("explore", "--terrain", "natural", "--budget", "4", "--model", "forward", "-o", str(log), "--json",
                   timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["probes"] == 4 and out["curve"][-1]["mae"] is not None and 0 < out["curve"][-1]["mae"] < 0.3
