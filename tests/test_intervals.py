"""Every prediction a value and a calibrated interval (analysis.intervals): on synthetic footholds whose labels
carry a known noise, the 90% intervals cover 90% of new labels; a model that cannot say falls back, named."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.footholds import Footholds
from analysis.intervals import bounds, calibrated, conformal_half_width
from analysis.predictors import FALLBACK, ClusterModel, PhysicsModel
from contract.probemaths import planar_mu_f

NOISE = 0.05  # the labels' noise: a 90% interval is then about +-1.645 x 0.05


def synthetic(n: int, seed: int) -> Footholds:
    """Footholds on slopes of 0-23°, friction 0.8, labels the planar formula plus white noise."""
    rng = np.random.default_rng(seed)
    alpha = rng.uniform(0.0, 0.4, n)
    X = np.column_stack([alpha + rng.normal(0, 0.02, n), rng.normal(size=n)])
    mu = planar_mu_f(0.8, alpha) + rng.normal(0.0, NOISE, n)
    return Footholds(rng.uniform(-0.1, 0.1, (n, 2)), X, mu, slope=alpha)


def test_conformal_half_width_is_the_finite_sample_quantile() -> None:
    r = np.arange(1, 20, dtype=float)  # 19 residuals: the 18th smallest covers 90% ((19 + 1) 0.9 = 18)
    assert conformal_half_width(r, 0.9) == 18.0
    assert conformal_half_width(r[:5], 0.9) == np.inf  # too few to say
    assert conformal_half_width(np.array([1.0, np.nan, 2.0] * 10), 0.9) == np.inf  # a NaN counts as the largest


@pytest.mark.parametrize("model", [PhysicsModel(), ClusterModel(k=8)], ids=["physics", "cluster"])
def test_intervals_cover_ninety_percent_of_new_labels(model: PhysicsModel | ClusterModel) -> None:
    covered, widths = [], []
    for seed in range(4):
        data = synthetic(600, seed)
        train, test = data.take(np.arange(150)), data.take(np.arange(150, 600))
        cal = calibrated(model, Footholds.concat([train, test.unlabelled()]), 0.9, seed)
        lower, upper = bounds(cal["model"].predict(test.matrix(cal["model"].inputs)), cal["half_width"])
        covered.append(np.mean((test.mu >= lower) & (test.mu <= upper)))
        widths.append(cal["half_width"])
    print(f"{type(model).__name__}: coverage {np.round(covered, 3)}, half-widths {np.round(widths, 3)}")
    assert 0.86 <= np.mean(covered) <= 0.95
    if isinstance(model, PhysicsModel):  # the right model: its interval is the noise's own
        assert np.median(widths) == pytest.approx(1.645 * NOISE, rel=0.3)


def test_a_model_that_cannot_say_falls_back_and_says_so() -> None:
    """Footholds whose patches have holes get no cluster: the physics model predicts them; one without a
    known slope either gets the training mean. Nothing is left NaN."""
    data = synthetic(200, 9)
    data.X[:10] = np.nan  # holes: no cluster
    data.slope[:3] = np.nan  # ... and no slope either
    cal = calibrated(ClusterModel(k=5), data, 0.9)
    pred, source = cal["model"].predict_with_source(data.matrix(cal["model"].inputs))
    assert np.isfinite(pred).all()
    assert list(source[:3]) == ["mean"] * 3 and list(source[3:10]) == [FALLBACK] * 7
    assert set(source[10:]) == {"model"}
    np.testing.assert_allclose(pred[:3], np.nanmean(data.mu))
