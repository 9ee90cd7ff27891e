"""A prediction's parameters (`PredictParams`) and its result (`Prediction`): the cluster method's and every other
model's μ̂_F and interval at the target footholds and on the dense map; read back from prediction.npz, and printed."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from analysis.choices import MODELS, ORACLES
from analysis.dem import Dem
from analysis.features import FeatureSet
from analysis.forward import (
    DEM_CONTACT_CELL_M,
    DEM_CONTACT_TOLERANCE_M,
    DEM_SETTLE_FRICTION,
)
from analysis.validity import INDICES
from contract.errors import LogError
from contract.leg import FOOT_RADIUS
from contract.output import json_ready

COVERAGE = 0.9  # every prediction's interval covers a label with this probability


class PredictParams(BaseModel):
    """Everything the near-to-far prediction depends on."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    features: tuple[FeatureSet, ...] = ("F2",)
    method: str = "kmeans"
    k: int | None = Field(None, ge=2, description="None: chosen by `index` over `ks`")
    ks: tuple[int, ...] = tuple(range(2, 31))
    index: str = Field("DI", description="validity index choosing k (analysis.validity.INDICES)")
    split_seed: int = 0
    random_state: int = 0
    knn_neighbours: int = Field(5, ge=1)
    surface: Literal["foot", "terrain"] = Field(
        "foot", description="features of the DEM as the ball foot meets it (analysis.dem.foot_surface), "
                            "or of the bare DEM as in the paper")
    foot_radius_m: float = Field(FOOT_RADIUS, gt=0, description="the ball foot's radius (4 cm diameter)")
    models: tuple[str, ...] = Field(("cluster",), description="predictors to run (analysis.choices.MODELS); "
                                                              "the cluster method always runs: it is the reference")
    slope_step_m: float = Field(0.004, gt=0, le=0.02, description="central differences of the contact slope α")
    # the forward model's contacts on the DEM. Chosen on the bench's natural sessions (bench/bench_predict.py,
    # one log fitted, the other predicted): 4 mm and 0.2 mm, the simulator's own, gave 0.054; 6 mm and 1 mm
    # 0.044, the DEM's depth noise averaged out
    contact_cell_m: float = Field(DEM_CONTACT_CELL_M, gt=0, le=0.02, description="the forward model: the DEM "
                                  "averaged over blocks this wide for the ball's contacts")
    contact_tolerance_m: float = Field(DEM_CONTACT_TOLERANCE_M, gt=0, le=0.005, description="the forward model: a "
                                       "point this close to the resting ball on the DEM shares its load")
    contact_scale: Literal["cv", "fixed"] = Field(
        "cv", description="the forward model: the scale (block width, tolerance) of its contacts on the DEM chosen "
                          "from analysis.forward.CONTACT_SCALES by cross-validation inside the training footholds "
                          "(cv), or contact_cell_m and contact_tolerance_m as given (fixed)")
    settle_friction: float = Field(DEM_SETTLE_FRICTION, gt=0, le=3, description="the forward model: the friction "
                                   "a ball put down on the DEM slides under until it rests (the oracle: the true one)")
    coverage: float = Field(COVERAGE, gt=0, lt=1, description="every prediction's interval covers a label with "
                            "this probability (split conformal on the training footholds' cross-validation)")

    @field_validator("models")
    @classmethod
    def _known_models(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        names = MODELS if "all" in v else v
        unknown = [m for m in names if m not in MODELS]
        if unknown or not names:
            raise ValueError(f"unknown model(s) {unknown}; choose from {', '.join(MODELS)} or all")
        return tuple(dict.fromkeys(("cluster", *names)))

    @field_validator("index")
    @classmethod
    def _known_index(cls, v: str) -> str:
        if v not in INDICES or INDICES[v].fuzzy_only:
            raise ValueError(f"index must be one of {', '.join(k for k, i in INDICES.items() if not i.fuzzy_only)}")
        return v


@dataclass
class Prediction:
    """The cluster method's result (the paper's reference: today's fields) and every model's."""

    k: int
    k_rule: str
    mae: float
    unknown_fraction: float
    n_train: int
    n_test: int
    sweep: list[dict]
    baseline: dict
    global_mean_mae: float
    test_mu: np.ndarray
    test_pred: np.ndarray
    cluster_mu: np.ndarray  # (k,) NaN = unknown
    features: list[str]
    models: list[dict] = field(default_factory=list)  # {"name", "mae", "unknown_fraction", "n_test", ...}
    model_preds: dict[str, np.ndarray] = field(default_factory=dict, repr=False)  # on the tested footholds
    model_maps: dict[str, np.ndarray] = field(default_factory=dict, repr=False)  # μ_F map per model
    # every model with its fallback: the tested footholds' predictions and 90% bounds, and its maps' lower bound
    filled_preds: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    test_bounds: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)
    lower_maps: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    test_ids: list[str] = field(default_factory=list, repr=False)
    # the forward model's contacts on the DEM: the scale used, and how it was chosen (analysis.predictors.
    # choose_contact_scale); empty without a forward model
    contact_scale: dict = field(default_factory=dict)
    mu_map: np.ndarray | None = None  # the cluster method's map (the paper's Fig. 9)
    cluster_map: np.ndarray | None = None
    dem: Dem | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        return json_ready({"k": self.k, "k_rule": self.k_rule, "mae": self.mae,
                           "unknown_fraction": self.unknown_fraction,
                           "n_train": self.n_train, "n_test": self.n_test, "sweep": self.sweep,
                           "baseline": self.baseline, "global_mean_mae": self.global_mean_mae,
                           "cluster_mu": self.cluster_mu.tolist(), "features": self.features, "models": self.models,
                           "contact_scale": self.contact_scale})

    def save(self, path: str | Path, inputs: Sequence[str | Path] = (), force: bool = False) -> Path:
        """Written whole or not at all; `out` becomes out.npz (the path returned)."""
        import json

        from contract.output import atomic_output, npz_path

        path = npz_path(path)
        extra: dict[str, np.ndarray | float | None] = {}
        if self.mu_map is not None and self.dem is not None:
            extra = {"mu_map": self.mu_map.astype(np.float32), "unknown": ~np.isfinite(self.mu_map),
                     "cluster_map": self.cluster_map, "heights": self.dem.heights.astype(np.float32),
                     "cell_size": self.dem.cell_size, "origin": np.asarray(self.dem.origin)}
            extra |= {f"mu_map_{name}": m.astype(np.float32) for name, m in self.model_maps.items()}
            extra |= {f"mu_lower_{name}": m.astype(np.float32) for name, m in self.lower_maps.items()}
        extra |= {f"test_pred_{name}": v for name, v in self.model_preds.items()}
        extra |= {f"test_filled_{name}": v for name, v in self.filled_preds.items()}
        extra |= {f"test_{side}_{name}": b[k] for name, b in self.test_bounds.items()
                  for k, side in enumerate(("lower", "upper"))}
        extra["test_ids"] = np.array(self.test_ids, dtype=str)
        with atomic_output(path, inputs, force) as tmp, open(tmp, "wb") as f:
            # numpy's stub types **kwds like its allow_pickle argument
            np.savez_compressed(f, k=self.k, cluster_mu=self.cluster_mu, test_mu=self.test_mu,
                                test_pred=self.test_pred, summary=json.dumps(self.as_dict()),
                                **extra)  # type: ignore[arg-type]  # numpy stubs: see above
        return path


def read_prediction(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of a `footprobe predict` output, checked (a one-line LogError otherwise)."""
    from contract.npz import NpzError, read_npz

    try:
        d = read_npz(path, ("k", "cluster_mu"), "prediction")
    except NpzError as exc:
        raise LogError(str(exc)) from None
    if "mu_map" in d:
        shapes = {k: d[k].shape for k in ("mu_map", "cluster_map", "heights") if k in d}
        if len(shapes) != 3 or len(set(shapes.values())) != 1 or d["mu_map"].ndim != 2:
            raise LogError(f"{path}: mu_map, cluster_map and heights must be 2-D grids of one shape, got {shapes}")
    return d


def best_calibrated(models: Sequence[dict]) -> str | None:
    """The non-oracle model of the smallest cross-validated MAE on the training footholds (never the test's)."""
    rows = [m for m in models if m["name"] not in ORACLES and (m.get("interval") or {}).get("cv_mae") is not None
            and np.isfinite(m["interval"]["cv_mae"])]
    return min(rows, key=lambda m: m["interval"]["cv_mae"])["name"] if rows else None


def format_models(models: Sequence[dict]) -> str:
    """The comparison table: one line per model; with its fallback, every tested foothold's MAE, and the 90%
    interval's half-width (its coverage of the tested labels)."""
    fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    lines = ["  model            MAE  unknown  all (fallback)  interval +-  covers  tested  notes"]
    for m in models:
        notes = ", ".join(f"{k} {fmt(v) if isinstance(v, float) else v}" for k, v in m.items()
                          if k in ("k", "friction", "correction", "note"))
        iv, fb = m.get("interval") or {}, m.get("fallback") or {}
        n_fb = len(fb.get("footholds", ())) + len(fb.get("mean", ()))
        lines.append(f"  {m['name']:<14} {fmt(m['mae'])}    {fmt(m['unknown_fraction'])}  "
                     f"{fmt(m.get('mae_with_fallback'))} ({n_fb:3d})     {fmt(iv.get('half_width'))}   "
                     f"{fmt(iv.get('test_coverage'))}  {m['n_test']:6d}  {notes}")
    return "\n".join(lines)


def format_prediction(p: Prediction) -> str:
    d = p.as_dict()
    fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    lines = [f"k = {d['k']} ({d['k_rule']}): MAE {fmt(d['mae'])}, unknown {fmt(d['unknown_fraction'])} "
             f"({d['n_train']} labelled footholds train, {d['n_test']} tested)",
             f"baseline {d['baseline']['name']}: MAE {fmt(d['baseline']['mae'])}; global mean: MAE "
             f"{fmt(d['global_mean_mae'])}", "     k    MAE  unknown  index"]
    key = next((k for k in d["sweep"][0] if k not in ("k", "mae", "unknown_fraction")), None) if d["sweep"] else None
    for r in d["sweep"]:
        mark = " <" if r["k"] == d["k"] else ""
        lines.append(f"  {r['k']:4d}  {fmt(r['mae'])}    {fmt(r['unknown_fraction'])}  {fmt(r.get(key))}{mark}")
    if len(d["models"]) > 1:
        lines += ["models on the same tested footholds:", format_models(d["models"])]
    if d["contact_scale"]:
        lines.append(format_contact_scale(d["contact_scale"]))
    return "\n".join(lines)


def format_contact_scale(c: dict) -> str:
    """One line: the forward model's contacts on the DEM, and how their scale was chosen."""
    line = (f"forward model's contacts on the DEM: {1e3 * c['cell_m']:g} mm blocks, "
            f"{1e3 * c['tolerance_m']:g} mm tolerance")
    if c.get("chosen_by") == "cross_validation":
        scores = ", ".join(f"{1e3 * a:g}/{1e3 * b:g} mm " + ("-" if v is None else f"{v:.4f}")
                           for (a, b), v in zip(c["scales"], c["cv_mae"], strict=True))
        line += f", chosen by {c['folds']}-fold cross-validation inside the training footholds (CV MAE: {scores})"
    else:
        line += f" ({c.get('chosen_by', 'fixed')})"
    return line
