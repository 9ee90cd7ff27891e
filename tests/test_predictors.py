"""The predictors: scikit-learn estimators on the footholds' columns (`Footholds.matrix`), the contact slope, the
physics fit and the hybrid's choice."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.utils.estimator_checks import parametrize_with_checks

from analysis.choices import MODELS
from analysis.dem import Dem, foot_surface
from analysis.footholds import Footholds, contact_slope, slope_map
from analysis.forward import as_contacts
from analysis.hybrid import BLEND, ForwardMean, HybridModel
from analysis.models import make_model
from analysis.predictors import ClusterModel, KnnModel, OracleModel, PhysicsModel, WithFallback, fit_on, mae, predict_on
from contract.probemaths import planar_mu_f


def footholds(n: int = 240, seed: int = 0, friction: float = 0.7, bonus: float = 0.0) -> Footholds:
    """Slopes of 0-40°, μ_F from the physics with noise; with `bonus`, footholds whose first feature is
    above 0.5 (a terrain class the slope does not show) hold `bonus` better."""
    rng = np.random.default_rng(seed)
    alpha = np.radians(rng.uniform(0, 40, n))
    X = np.column_stack([rng.random(n), rng.random(n), alpha + rng.normal(0, 0.02, n)])
    mu = planar_mu_f(friction, alpha) + bonus * (X[:, 0] > 0.5) + rng.normal(0, 0.02, n)
    phi = rng.uniform(0, 2 * np.pi, n)  # the slopes' directions, for the forward models' single contacts
    normals = as_contacts(np.column_stack([np.sin(alpha) * np.cos(phi), np.sin(alpha) * np.sin(phi), np.cos(alpha)]))
    return Footholds(rng.uniform(-0.1, 0.1, (n, 2)), X, mu, slope=alpha, true_slope=alpha,
                     friction=np.full(n, friction), contacts=normals, true_contacts=normals)


def test_models_are_sklearn_estimators() -> None:
    train, test = footholds(seed=1), footholds(seed=2)
    for name in MODELS:
        model = make_model(name, protocol=train.protocol)
        assert clone(model).get_params() == model.get_params()
        pred = model.fit(train.matrix(model.inputs), train.mu).predict(test.matrix(model.inputs))
        assert pred.shape == (len(test),) and np.isfinite(pred).mean() > 0.9
        assert mae(pred, test.mu) < 0.2, name
        assert model.score(test.matrix(model.inputs), test.mu) == pytest.approx(-mae(pred, test.mu))
        assert any(k.endswith("_") and not k.startswith("_") for k in vars(model)), name  # fitted attributes


def test_physics_recovers_the_friction() -> None:
    model = fit_on(PhysicsModel(), footholds(friction=0.62))
    assert model.friction_ == pytest.approx(0.62, abs=0.01)
    assert planar_mu_f(0.8, np.radians([0.0, 60.0])).tolist() == [pytest.approx(0.8), 0.0]  # too steep: 0


def test_hybrid_learns_what_the_slope_does_not_show() -> None:
    train, test = footholds(seed=3, bonus=0.25), footholds(seed=4, bonus=0.25)
    hybrid = fit_on(HybridModel(protocol=train.protocol), train)
    assert hybrid.correction_ in ("cluster", "gbm") and hybrid.cv_mae_[hybrid.correction_] < hybrid.cv_mae_["none"]
    physics = fit_on(PhysicsModel(), train)
    assert mae(predict_on(hybrid, test), test.mu) < 0.6 * mae(predict_on(physics, test), test.mu)
    with pytest.raises(ValueError, match="correction"):
        fit_on(HybridModel(correction="forest"), train)


def test_hybrid_averages_forward_and_physics_where_their_errors_differ() -> None:
    """The slope the physics model reads and the contact the forward model reads each off by its own 4° (a DEM's
    normals and its foot surface): their mean cross-validates best, and predicts new footholds better than
    either alone (by 1/sqrt(2) for independent errors, less the labels' own noise)."""
    def seen(seed: int, n: int = 200) -> Footholds:
        f = footholds(n=n, seed=seed)
        rng = np.random.default_rng(seed + 100)
        slope = f.true_slope + rng.normal(0, np.radians(4), n)
        alpha = np.clip(f.true_slope + rng.normal(0, np.radians(4), n), 0, None)
        phi = rng.uniform(0, 2 * np.pi, n)
        normals = as_contacts(np.column_stack([np.sin(alpha) * np.cos(phi), np.sin(alpha) * np.sin(phi),
                                               np.cos(alpha)]))
        return Footholds(f.xy, rng.random(f.X.shape), f.mu, slope=slope, true_slope=f.true_slope,
                         friction=f.friction, contacts=normals, true_contacts=f.true_contacts)

    train, test = seen(3), seen(4)
    hybrid = fit_on(HybridModel(protocol=train.protocol), train)
    assert hybrid.correction_ == BLEND and hybrid.cv_mae_[BLEND] < min(hybrid.cv_mae_["forward"],
                                                                        hybrid.cv_mae_["none"])
    physics = predict_on(fit_on(PhysicsModel(), train), test)
    forward = predict_on(fit_on(WithFallback(make_model("forward", protocol=train.protocol)), train), test)
    np.testing.assert_allclose(predict_on(hybrid, test), 0.5 * (physics + forward))
    assert mae(predict_on(hybrid, test), test.mu) < 0.85 * min(mae(physics, test.mu), mae(forward, test.mu))


def test_the_forward_and_cluster_mean_keeps_the_forward_model_where_no_cluster_is_known() -> None:
    """forward+cluster: the mean where the cluster method knows the foothold's cluster, the forward model's own
    prediction where it does not (a patch with holes), never the physics fallback's mean with it."""
    train, test = footholds(seed=6), footholds(seed=7)
    test.X[::3, 0] = np.nan  # patches with holes: no cluster
    inputs = ("features", "slope", "contacts")
    blend = ForwardMean("near_to_far", protocol=train.protocol).fit(train.matrix(inputs), train.mu)
    forward = fit_on(WithFallback(make_model("forward", protocol=train.protocol)), train)
    cluster = fit_on(WithFallback(ClusterModel()), train)
    c, source = cluster.predict_with_source(test.matrix(cluster.inputs))
    f = predict_on(forward, test)
    got = blend.predict(test.matrix(inputs))
    known = source == "model"
    assert known.sum() and (~known).sum()
    np.testing.assert_allclose(got[known], 0.5 * (f[known] + c[known]))
    np.testing.assert_array_equal(got[~known], f[~known])
    with pytest.raises(ValueError, match="other"):
        ForwardMean("knn", protocol=train.protocol).fit(train.matrix(inputs), train.mu)


def test_cluster_model_is_the_paper_method() -> None:
    f = footholds(seed=5)
    f.mu[::2] = np.nan  # unlabelled footholds join the clustering, not the labels
    model = ClusterModel(k=4).fit(f.X, f.mu)
    labels = model.clusters(f.X)
    for c in range(4):
        members = (labels == c) & np.isfinite(f.mu)
        assert model.cluster_mu_[c] == pytest.approx(f.mu[members].mean())
    holes = f.X.copy()
    holes[0, 0] = np.nan
    assert np.isnan(model.predict(holes)[0])  # a patch with holes: unknown


def test_oracle_needs_a_ground_truth() -> None:
    f = footholds()
    with pytest.raises(ValueError, match="virtual-rig"):
        fit_on(OracleModel(), Footholds(f.xy, f.X, f.mu, slope=f.slope))
    assert mae(predict_on(fit_on(OracleModel(), f), f), f.mu) < 0.03


def test_contact_slope_of_a_plane_and_of_a_valley() -> None:
    c = (np.arange(201) - 100) * 1e-3
    X, Y = np.meshgrid(c, c)
    plane = Dem(np.tan(np.radians(20)) * X, 1e-3, (c[0], c[0]), None, None, {})
    alpha = contact_slope(foot_surface(plane), np.array([[0.0, 0.0], [0.03, -0.02]]))
    np.testing.assert_allclose(np.degrees(alpha), 20.0, atol=1e-6)
    # a V valley along y with 30° flanks, falling 5° along its floor: the ball rests on both flanks and
    # can slide only along the floor, so its slope is the floor's, not the flanks' (the corner sits half
    # a cell off the crease, which leaves ~2° of the flanks)
    valley = Dem(np.tan(np.radians(30)) * np.abs(X) - np.tan(np.radians(5)) * Y, 1e-3, (c[0], c[0]), None, None, {})
    foot = foot_surface(valley)
    assert np.degrees(contact_slope(foot, np.array([[0.0, 0.0]])))[0] == pytest.approx(5.0, abs=2.5)
    assert np.degrees(contact_slope(foot, np.array([[0.04, 0.0]])))[0] == pytest.approx(30.4, abs=0.5)
    assert np.isnan(slope_map(foot)[:21]).all()  # the ball's footprint leaves the DEM there


def test_logs_of_different_protocols_pool_for_every_model_but_the_forward_ones() -> None:
    from contract.probemaths import ProbeProtocol

    a, b = footholds(seed=1), footholds(seed=2)
    b.protocol = ProbeProtocol(tangential_ramp_per_s=0.5)
    pooled = Footholds.concat([a, b])
    assert pooled.protocol is None
    assert np.isfinite(predict_on(fit_on(PhysicsModel(), pooled), pooled)).all()
    for name in ("forward", "forward_oracle"):
        with pytest.raises(ValueError, match="different protocols"):
            fit_on(make_model(name, protocol=pooled.protocol), pooled)
    assert Footholds.concat([a, footholds(seed=3)]).protocol == a.protocol


def test_the_forward_models_sweep_steps_by_the_logs_control_period(tmp_path) -> None:
    """A rig ticking at 2 ms reads a coarser sweep than one at 1 ms: the footholds carry their log's control period
    (its rig config's `drives.sync_period_s`), and the forward models sweep with it."""
    from analysis.footholds import Footholds
    from analysis.forward import forward_mu_f
    from analysis.labels import log_control_period_s
    from analysis.predictors import ForwardOracleModel
    from contract.probemaths import CONTROL_PERIOD_S, ProbeProtocol
    from logformat.reader import Log
    from logformat.writer import Recorder
    from rig.config import RigConfig

    rng = np.random.default_rng(4)
    tilt = rng.uniform(0.05, 0.4, 40)
    normals = np.full((40, 4, 3), np.nan)
    normals[:, 0] = np.column_stack([np.sin(tilt), np.zeros(40), np.cos(tilt)])
    p = ProbeProtocol(rotation_hz=7.0)
    fh = Footholds(np.zeros((40, 2)), np.zeros((40, 1)), np.full(40, 0.5), friction=np.full(40, 0.7),
                   true_contacts=normals, protocol=p, period_s=2e-3)
    model = fit_on(ForwardOracleModel(protocol=fh.protocol, period_s=fh.period_s), fh)
    got = predict_on(model, fh)
    np.testing.assert_array_equal(got, forward_mu_f(normals, 0.7, p, 2e-3))
    assert np.abs(got - forward_mu_f(normals, 0.7, p, CONTROL_PERIOD_S)).max() > 1e-3  # the period matters
    cfg = RigConfig()
    cfg.drives.sync_period_s = 2e-3
    with Recorder(tmp_path / "slow.mcap", rig_config=cfg, handle_sigterm=False):
        pass
    with Log.open(tmp_path / "slow.mcap") as log:
        assert log_control_period_s(log) == 2e-3
    with Recorder(tmp_path / "none.mcap", handle_sigterm=False):
        pass
    with Log.open(tmp_path / "none.mcap") as log:
        assert log_control_period_s(log) == CONTROL_PERIOD_S


@parametrize_with_checks([ClusterModel(k=3), KnnModel(), PhysicsModel(), OracleModel(), WithFallback(KnnModel())])
def test_the_predictors_pass_scikit_learns_estimator_checks(estimator, check) -> None:
    """On any array: X's last columns are the named ones a model takes (α; true α, friction), the features all
    before them. The forward models and the hybrid take 12-13 columns of contacts, wider than the checks' arrays:
    the test below puts them through scikit-learn's tools on their own columns."""
    check(estimator)


@pytest.mark.parametrize("name", ["forward", "forward_oracle", "hybrid", "cluster", "physics"])
def test_the_predictors_compose_with_scikit_learns_tools(name: str) -> None:
    """cross_val_score, GridSearchCV and a Pipeline take them on the footholds' matrix; a pickle round trip
    predicts the same."""
    import pickle

    from sklearn.model_selection import GridSearchCV, KFold, cross_val_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import FunctionTransformer

    f = footholds(n=120, seed=6)
    model = make_model(name, protocol=f.protocol)
    if name == "hybrid":  # its own 5-fold choice among the forward and cluster alternatives, in every fit: kept out
        model.set_params(alternatives=())
    X, y = f.matrix(model.inputs), f.mu
    scores = cross_val_score(model, X, y, cv=KFold(3, shuffle=True, random_state=0))
    assert scores.shape == (3,) and np.all(scores > -0.2), scores  # -MAE on held-out folds
    grid = {"forward": {"mu_range": [(0.05, 3.0), (0.05, 1.0)]}, "forward_oracle": {"period_s": [1e-3, 2e-3]},
            "hybrid": {"correction": ["none", "gbm"]}, "cluster": {"k": [3, 6]},
            "physics": {"mu_range": [(0.05, 3.0)]}}[name]
    search = GridSearchCV(model, grid, cv=KFold(2, shuffle=True, random_state=0)).fit(X, y)
    assert search.best_params_.keys() == grid.keys()
    pipe = make_pipeline(FunctionTransformer(lambda a: a), clone(model)).fit(X, y)
    fitted = clone(model).fit(X, y)
    np.testing.assert_array_equal(pipe.predict(X), fitted.predict(X))
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(fitted)).predict(X), fitted.predict(X))


def test_no_footholds_to_predict_is_no_prediction() -> None:
    """A target with no footholds (a DEM the training half leaves nothing of): every model predicts nothing."""
    train = footholds(seed=7)
    none = train.take(np.zeros(len(train), dtype=bool))
    for name in MODELS:
        model = fit_on(make_model(name, protocol=train.protocol), train)
        assert predict_on(model, none).shape == (0,), name


def test_the_contact_scale_is_the_one_whose_forward_model_fits_the_labels_in_cross_validation() -> None:
    """`choose_contact_scale`: the labels come from the contacts at scale 1 (friction 0.8, label noise); the
    other scales' contacts are tilted at random. Scale 1 wins; a scale that places the ball at a few footholds
    only is no candidate (NaN), however well it fits those; too few labels for the folds keep the default, and
    so does a scale no better than it by more than the noise."""
    from analysis.forward import as_contacts, forward_mu_f
    from analysis.predictors import choose_contact_scale
    from contract.probemaths import ProbeProtocol

    rng = np.random.default_rng(5)
    n, protocol = 60, ProbeProtocol()
    a, phi = rng.uniform(0, 0.5, n), rng.uniform(0, 2 * np.pi, n)
    true = np.stack([np.sin(a) * np.cos(phi), np.sin(a) * np.sin(phi), np.cos(a)], axis=-1)
    mu = forward_mu_f(as_contacts(true), 0.8, protocol) + rng.normal(0, 0.01, n)
    scaled = np.repeat(as_contacts(true)[:, None], 4, axis=1)
    for s in (0, 2):
        tilted = true + rng.normal(0, 0.15, (n, 3))
        scaled[:, s, 0] = tilted / np.linalg.norm(tilted, axis=1, keepdims=True)
    scaled[10:, 3] = np.nan  # scale 3: the true contacts, but placed at 10 footholds of 60
    best, scores, folds = choose_contact_scale(scaled, mu, protocol, 1e-3, default=0)
    assert best == 1 and scores[1] < min(scores[0], scores[2]) and np.isnan(scores[3]) and folds == 5
    assert choose_contact_scale(scaled[:3], mu[:3], protocol, 1e-3, default=2)[0] == 2
    # two scales as good as each other (each the true contacts tilted by 1 deg of its own noise): whichever is
    # the default stays, though one of them has the lower CV score
    twins = np.repeat(as_contacts(true)[:, None], 2, axis=1)
    for s in (0, 1):
        tilted = true + rng.normal(0, 0.017, (n, 3))
        twins[:, s, 0] = tilted / np.linalg.norm(tilted, axis=1, keepdims=True)
    _, scores, _ = choose_contact_scale(twins, mu, protocol, 1e-3, default=0)
    assert scores[0] != scores[1]
    assert [choose_contact_scale(twins, mu, protocol, 1e-3, default=d)[0] for d in (0, 1)] == [0, 1]
