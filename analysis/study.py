"""The paper's clustering study (§IV.A): validity sweeps over k on the synthetic set or any feature table."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict
from sklearn.metrics import adjusted_rand_score

from analysis.cluster import make_estimator
from analysis.features import FeatureParams, FeatureSet, foothold_features
from analysis.synthetic import synthetic_footholds
from analysis.tables import silhouette_plot
from analysis.validity import (
    TABLE_I,
    TABLE_II,
    Scale,
    Sweep,
    default_indices,
    scale_features,
    silhouette_samples,
    sweep,
)


class Reading(BaseModel):
    """How the synthetic study reads two choices the paper leaves open (issue #13, README).

    - ``paper``: rotations by multiples of 90° (the square sub-regions map onto themselves, and the
      printed eccentricity -4μ11² is invariant to them), and F2's moments of the raw heights above a base
      level, as the paper's μpq of h itself: every patch lies `base_m` = 50 mm above its base (its lowest
      point is then >= 26 mm above it: the 50° incline spans ±24 mm), like a terrain sample on a table.
    - ``robust``: arbitrary angles, and the moments of h - min over each sub-region (offset invariant,
      footprobe's default for real terrain).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    rotation: Literal["any", "quarter", "none"]
    mass: Literal["above_min", "raw"]
    base_m: float = 0.0

    def features(self, params: FeatureParams | None = None) -> FeatureParams:
        return (params or FeatureParams()).model_copy(update={"mass": self.mass})


READINGS = {"paper": Reading(name="paper", rotation="quarter", mass="raw", base_m=0.05),
            "robust": Reading(name="robust", rotation="any", mass="above_min")}

EXCLUDED_COLUMNS = {"id", "label", "labels", "shape", "probe_id", "foothold_id", "cluster", "mu_f", "outcome"}


MAX_K = 1000  # cluster counts beyond this are beyond any foothold set's size


def parse_ks(text: str) -> list[int]:
    """'3..9', '3-9', '3,5,7' or '6'; every count in 1..MAX_K."""
    text = text.strip()
    for sep in ("..", "-"):
        if sep in text:
            lo, hi = (int(t) for t in text.split(sep, 1))
            if hi < lo:
                raise ValueError(f"empty cluster range {text!r}")
            _bounded(lo, hi, text)
            return list(range(lo, hi + 1))
    ks = [int(t) for t in text.split(",") if t.strip()]
    if ks:
        _bounded(min(ks), max(ks), text)
    return ks


def _bounded(lo: int, hi: int, text: str) -> None:
    if lo < 1 or hi > MAX_K:  # before any list is built: 3..100000000000 is refused, not expanded
        raise ValueError(f"cluster counts must be in 1..{MAX_K}, got {text!r}")


def paper_indices(method: str) -> tuple[str, ...]:
    """Table I's indices for crisp methods, Table II's for fuzzy C-means, then the extras."""
    first = TABLE_II if method == "fcm" else TABLE_I
    return tuple(dict.fromkeys((*first, *default_indices(method))))


def synthetic_set(reading: Reading, *, variations: int = 8, noise: float = 0.2e-3,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    patches, shapes = synthetic_footholds(variations=variations, noise=noise, seed=seed, rotation=reading.rotation)
    return patches + reading.base_m, shapes


def synthetic_study(features: FeatureSet = "F2", methods: Sequence[str] = ("kmeans", "fcm"),
                    ks: Sequence[int] = range(3, 10), *, variations: int = 8, noise: float = 0.2e-3,
                    seed: int = 0, reading: Reading | str = "robust", scale: Scale = "range",
                    params: FeatureParams | None = None) -> list[Sweep]:
    reading = READINGS[reading] if isinstance(reading, str) else reading
    patches, _ = synthetic_set(reading, variations=variations, noise=noise, seed=seed)
    X, _ = foothold_features(patches, (features,), reading.features(params))
    return [sweep(X, m, ks, paper_indices(m), features=features, random_state=seed, scale=scale) for m in methods]


def shape_recovery(reading: Reading | str = "robust", k: int = 6, method: str = "kmeans", *, variations: int = 8,
                   noise: float = 0.2e-3, seed: int = 0, scale: Scale = "range") -> dict[str, float]:
    """Fig. 5's question as a number: the adjusted Rand index of the k-cluster partition against the true
    shapes, per feature set (1 = the six shapes recovered exactly, 0 = chance)."""
    reading = READINGS[reading] if isinstance(reading, str) else reading
    patches, shapes = synthetic_set(reading, variations=variations, noise=noise, seed=seed)
    out = {}
    for fs in ("F1", "F2", "F3"):
        X, _ = foothold_features(patches, (fs,), reading.features())
        labels = make_estimator(method, k, seed).fit(scale_features(X, scale)).labels_
        out[fs] = float(adjusted_rand_score(shapes, labels))
    return out


def silhouette_paths(out: Path, reading: Reading | str = "robust", force: bool = False) -> dict[str, Path]:
    """Fig. 5's plot per feature set, checked against the output policy (nothing is opened)."""
    from contract.output import check_output

    name = reading if isinstance(reading, str) else reading.name
    suffix = "" if name == "robust" else f"_{name}"
    return {fs: check_output(Path(out) / f"silhouette_{fs}{suffix}.png", force=force) for fs in ("F1", "F2", "F3")}


def silhouette_figures(out: Path, k: int = 6, method: str = "fcm", *, variations: int = 8,
                       noise: float = 0.2e-3, seed: int = 0, reading: Reading | str = "robust",
                       scale: Scale = "range", force: bool = False) -> list[Path]:
    """Fig. 5: one silhouette plot per feature set, for the k-cluster `method` partition (each checked
    against the output policy before any is drawn)."""
    targets = silhouette_paths(out, reading, force)
    reading = READINGS[reading] if isinstance(reading, str) else reading
    patches, _ = synthetic_set(reading, variations=variations, noise=noise, seed=seed)
    paths = []
    for fs in ("F1", "F2", "F3"):
        X, _ = foothold_features(patches, (fs,), reading.features())
        Xs = scale_features(X, scale)
        labels = make_estimator(method, k, seed).fit(Xs).labels_
        values = silhouette_samples(Xs, labels)
        paths.append(silhouette_plot(values, labels, targets[fs],
                                     f"{fs}, {method} k={k}, {reading.name} reading: mean {np.mean(values):.2f}",
                                     force=force))
    return paths


def read_feature_table(path: str | Path) -> tuple[np.ndarray, list[str], int]:
    """Numeric feature columns of a .csv or .parquet table (id/label-like columns are left out).

    Returns the finite rows, the column names and how many rows had a missing or non-finite value."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.exists():
        raise ValueError(f"no such file: {path}")
    if path.suffix == ".parquet":
        table = pq.read_table(path)
    elif path.suffix in (".csv", ".txt"):
        table = pcsv.read_csv(path)
    else:
        raise ValueError(f"{path}: feature tables are .csv or .parquet")
    names = [f.name for f in table.schema
             if f.name.lower() not in EXCLUDED_COLUMNS
             and _numeric(f.type)]
    if not names:
        raise ValueError(f"{path} has no numeric feature columns")
    X = np.column_stack([table.column(n).to_numpy(zero_copy_only=False).astype(np.float64) for n in names])
    bad = ~np.isfinite(X).all(axis=1)
    if bad.all():
        raise ValueError(f"{path}: every row has a missing or non-finite feature")
    return X[~bad], names, int(bad.sum())


def _numeric(t: object) -> bool:
    import pyarrow.types as pt

    return pt.is_integer(t) or pt.is_floating(t)
