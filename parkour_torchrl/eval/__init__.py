"""Evaluation helpers: learning-curve plots of training runs and the random-policy baseline."""

from parkour_torchrl.eval.baseline import gaussian_random_policy, random_policy_metrics
from parkour_torchrl.eval.curves import COMPARISON_METRICS, plot_learning_curves, plot_run_comparison, read_scalars

__all__ = [
    "COMPARISON_METRICS",
    "gaussian_random_policy",
    "plot_learning_curves",
    "plot_run_comparison",
    "random_policy_metrics",
    "read_scalars",
]
