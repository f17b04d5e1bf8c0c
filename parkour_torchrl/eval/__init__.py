"""Evaluation helpers: learning-curve plots, the random and standing baselines, the locomotion evaluation,
the parkour evaluation per terrain type x row, the box benchmark and a chase-camera video."""

from parkour_torchrl.eval.baseline import gaussian_random_policy, random_policy_metrics, zero_action_policy
from parkour_torchrl.eval.box_benchmark import (
    BoxTrialResult,
    box_env_kwargs,
    box_table,
    box_trial_outcome,
    plot_box,
    run_box_benchmark,
    success_interval,
    summarize_box,
)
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
    EvalStep,
    evaluate_locomotion,
    locomotion_table,
    parkour_base_env,
    spread_levels,
    summarize_locomotion,
    training_env_kwargs,
)
from parkour_torchrl.eval.terrain_eval import (
    PARKOUR_METRICS,
    evaluate_parkour,
    parkour_env_kwargs,
    parkour_table,
    plot_parkour,
    summarize_by_tile,
)
from parkour_torchrl.eval.video import ChaseVideo

__all__ = [
    "BoxTrialResult",
    "COMPARISON_METRICS",
    "ChaseVideo",
    "EvalStep",
    "LEVELS",
    "LOCOMOTION_METRICS",
    "PARKOUR_METRICS",
    "box_env_kwargs",
    "box_table",
    "box_trial_outcome",
    "evaluate_locomotion",
    "evaluate_parkour",
    "gaussian_random_policy",
    "locomotion_table",
    "parkour_base_env",
    "parkour_env_kwargs",
    "parkour_table",
    "plot_box",
    "plot_learning_curves",
    "plot_parkour",
    "plot_run_comparison",
    "plot_run_curves",
    "random_policy_metrics",
    "read_scalars",
    "run_box_benchmark",
    "spread_levels",
    "success_interval",
    "summarize_box",
    "summarize_by_tile",
    "summarize_locomotion",
    "training_env_kwargs",
    "zero_action_policy",
]
