"""Evaluation helpers: learning-curve plots of training runs."""

from parkour_torchrl.eval.curves import plot_learning_curves, read_scalars

__all__ = ["plot_learning_curves", "read_scalars"]
