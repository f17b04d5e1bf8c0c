"""Checkpointing, logging and metric helpers shared by the recipes.

The generators' state is saved and restored with a checkpoint
(:func:`make_training_checkpoint`, :func:`restore_random_state`); the two functions
behind them, ``rng_state`` and ``set_rng_state``, stay in :mod:`parkour_torchrl.utils.checkpoint`.
"""

from parkour_torchrl.utils.allocator import keep_freed_memory
from parkour_torchrl.utils.checkpoint import (
    check_model_matches,
    load_checkpoint,
    load_model_state,
    make_training_checkpoint,
    restore_random_state,
    restore_training_checkpoint,
    weights_only,
    save_checkpoint,
)
from parkour_torchrl.utils.config import config_for_resume, resolve_device
from parkour_torchrl.utils.recipe_config import check_ppo_teacher_config, check_student_config
from parkour_torchrl.utils.loggers import close_loggers, csv_scalars_dir, keep_scalars_through, log_metrics, make_loggers
from parkour_torchrl.utils.recipe_main import exit_on_config_error, register_resolvers, run_recipe
from parkour_torchrl.utils.resume import (
    REFERENCE_TEACHER,
    newest_teacher_checkpoint,
    prepare_run_dir,
    resume_config,
    resume_is_complete,
)
from parkour_torchrl.utils.training_loop import (
    save_iteration_checkpoint,
    stop_report,
    time_budget_left,
    time_budget_spent,
)
from parkour_torchrl.utils.metrics import (
    curriculum_metrics,
    expert_utilisation,
    mean_metrics,
    rollout_metrics,
    terrain_level_metrics,
)

__all__ = [
    "check_model_matches",
    "check_ppo_teacher_config",
    "check_student_config",
    "config_for_resume",
    "exit_on_config_error",
    "keep_freed_memory",
    "newest_teacher_checkpoint",
    "keep_scalars_through",
    "prepare_run_dir",
    "register_resolvers",
    "resolve_device",
    "resume_config",
    "resume_is_complete",
    "run_recipe",
    "save_iteration_checkpoint",
    "stop_report",
    "time_budget_left",
    "time_budget_spent",
    "close_loggers",
    "csv_scalars_dir",
    "curriculum_metrics",
    "expert_utilisation",
    "load_checkpoint",
    "load_model_state",
    "log_metrics",
    "make_training_checkpoint",
    "restore_random_state",
    "restore_training_checkpoint",
    "weights_only",
    "make_loggers",
    "mean_metrics",
    "rollout_metrics",
    "save_checkpoint",
    "terrain_level_metrics",
]
