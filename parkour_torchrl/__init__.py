"""parkour_torchrl: TorchRL components for vision-based quadruped parkour with sparse MoE actors."""

__version__ = "0.1.0"
