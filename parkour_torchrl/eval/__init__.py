"""Evaluation helpers: one rollout loop with observers, learning-curve plots, the random and standing baselines,
the locomotion evaluation, the parkour evaluation per terrain type x row, the box benchmark (in the env and the
in-env side of sim-to-sim), a chase-camera video and the MoE expert analysis."""

from parkour_torchrl.eval.baseline import random_policy_metrics, zero_action_policy
from parkour_torchrl.eval.box_benchmark import (
    TrialRecord,
    box_env_kwargs,
    box_table,
    box_trial_outcome,
    plot_box,
    run_box_benchmark,
    success_interval,
    summarize_trials,
)
from parkour_torchrl.eval.box_trials import BoxTrialConfig, env_box_trials, trials_report
from parkour_torchrl.eval.curves import (
    plot_run_comparison,
    plot_run_curves,
    read_scalars,
)
from parkour_torchrl.eval.expert_reports import (
    attribution_markdown,
    periodicity_markdown,
    plot_attribution,
    plot_gate_series,
    plot_utilisation,
    utilisation_markdown,
)
from parkour_torchrl.eval.expert_rollout import record_rollout
from parkour_torchrl.eval.experts import (
    attribution_by_component,
    autocorrelation,
    find_sparse_moe,
    gate_attribution,
    gate_periodicity,
    utilisation_report,
)
from parkour_torchrl.eval.locomotion import (
    LEVELS,
    evaluate_locomotion,
    locomotion_table,
    spread_levels,
    training_env_kwargs,
)
from parkour_torchrl.eval.rollout import EvalStep, diagnostics_on, evaluation_mode, parkour_base_env, rollout
from parkour_torchrl.eval.terrain_eval import (
    evaluate_parkour,
    parkour_env_kwargs,
    parkour_table,
    plot_parkour,
)
from parkour_torchrl.eval.video import ChaseVideo

__all__ = [
    "BoxTrialConfig",
    "ChaseVideo",
    "EvalStep",
    "LEVELS",
    "TrialRecord",
    "attribution_by_component",
    "attribution_markdown",
    "autocorrelation",
    "box_env_kwargs",
    "box_table",
    "box_trial_outcome",
    "diagnostics_on",
    "env_box_trials",
    "evaluate_locomotion",
    "evaluate_parkour",
    "evaluation_mode",
    "find_sparse_moe",
    "gate_attribution",
    "gate_periodicity",
    "locomotion_table",
    "parkour_base_env",
    "parkour_env_kwargs",
    "parkour_table",
    "periodicity_markdown",
    "plot_attribution",
    "plot_box",
    "plot_gate_series",
    "plot_parkour",
    "plot_run_comparison",
    "plot_run_curves",
    "plot_utilisation",
    "random_policy_metrics",
    "read_scalars",
    "record_rollout",
    "rollout",
    "run_box_benchmark",
    "spread_levels",
    "success_interval",
    "summarize_trials",
    "training_env_kwargs",
    "trials_report",
    "utilisation_markdown",
    "utilisation_report",
    "zero_action_policy",
]
