"""The names of the predictors and the exploration strategies, on their own: the command line offers them as
choices when it builds its parser, which every footprobe process does (the twin's real-time one too) and which
must not load the analysis stack. `analysis.predictors` and `analysis.exploration` build what they name."""

from typing import Literal

MODELS = ("cluster", "knn", "physics", "hybrid", "oracle", "forward", "forward_oracle")
ORACLES = ("oracle", "forward_oracle")  # need a virtual rig's ground truth; reported, never used to choose
STRATEGIES = ("grid", "random", "coverage", "uncertainty", "spread")
EXPLORE_MODELS = ("physics", "hybrid", "knn", "cluster", "forward", "auto")
# explore's default: the physics or the forward model, whichever cross-validates better on the labels so far
# (docs/exploration.md: bench_explore's measurements of 2026-12-24)
EXPLORE_MODEL: Literal["auto"] = "auto"
