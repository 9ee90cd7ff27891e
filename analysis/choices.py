"""The names of the predictors and the exploration strategies, on their own: the command line offers them as
choices when it builds its parser, which every footprobe process does (the twin's real-time one too) and which
must not load the analysis stack. `analysis.predictors` and `analysis.exploration` build what they name."""

MODELS = ("cluster", "knn", "physics", "hybrid", "oracle", "forward", "forward_oracle")
ORACLES = ("oracle", "forward_oracle")  # need a virtual rig's ground truth; reported, never used to choose
STRATEGIES = ("grid", "random", "coverage", "uncertainty", "spread")
EXPLORE_MODELS = ("physics", "hybrid", "knn", "cluster", "forward")
