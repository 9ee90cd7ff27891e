"""Every predictor by its name (`analysis.choices.MODELS`): `make_model`."""

from __future__ import annotations

from typing import Any

from analysis.choices import MODELS
from analysis.hybrid import HybridModel
from analysis.predictors import (
    ClusterModel,
    ForwardModel,
    ForwardOracleModel,
    KnnModel,
    OracleModel,
    PhysicsModel,
    _Model,
)
from contract.probemaths import CONTROL_PERIOD_S, ProbeProtocol


def make_model(name: str, random_state: int = 0, protocol: ProbeProtocol | None = None,
               period_s: float = CONTROL_PERIOD_S, **cluster: Any) -> _Model:
    """The predictor `name` (analysis.choices.MODELS); `protocol` and `period_s` (the footholds'): the sweep of the
    forward models."""
    if name == "cluster":
        return ClusterModel(random_state=random_state, **cluster)
    if name == "knn":
        return KnnModel()
    if name == "physics":
        return PhysicsModel()
    if name == "hybrid":
        return HybridModel(random_state=random_state, protocol=protocol, period_s=period_s)
    if name == "oracle":
        return OracleModel()
    if name == "forward":
        return ForwardModel(protocol=protocol, period_s=period_s)
    if name == "forward_oracle":
        return ForwardOracleModel(protocol=protocol, period_s=period_s)
    raise ValueError(f"unknown model {name!r}; choose from {', '.join(MODELS)} or all")
