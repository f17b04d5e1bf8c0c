"""Evaluation helpers: learning-curve plots, the random and standing baselines, the locomotion evaluation, the box benchmark."""

from parkour_torchrl.eval.baseline import gaussian_random_policy, random_policy_metrics, zero_action_policy
from parkour_torchrl.eval.box_benchmark import BoxTrialResult, box_trial_outcome, success_interval
from parkour_torchrl.eval.curves import (
    COMPARISON_METRICS,
    plot_learning_curves,
    plot_run_comparison,
    plot_run_curves,
    read_scalars,
)
from parkour_torchrl.eval.locomotion import (
    LEVELS,
    LOCOMOTION_METRICS,
    evaluate_locomotion,
    locomotion_table,
    parkour_base_env,
    spread_levels,
    summarize_locomotion,
    training_env_kwargs,
)

__all__ = [
    "BoxTrialResult",
    "COMPARISON_METRICS",
    "LEVELS",
    "LOCOMOTION_METRICS",
    "box_trial_outcome",
    "evaluate_locomotion",
    "gaussian_random_policy",
    "locomotion_table",
    "parkour_base_env",
    "plot_learning_curves",
    "plot_run_curves",
    "plot_run_comparison",
    "random_policy_metrics",
    "read_scalars",
    "spread_levels",
    "success_interval",
    "summarize_locomotion",
    "training_env_kwargs",
    "zero_action_policy",
]
