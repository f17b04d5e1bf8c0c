"""The training recipes' ``algo`` and ``student`` sections as dataclasses, and their checks before anything is built.

:class:`PPOConfig` is ``recipes/ppo_teacher.py``'s ``algo`` (its defaults are EP's,
``conf/algo/paper.yaml``; ``conf/algo/small.yaml`` lists the CPU preset's departures),
:class:`DAggerConfig` and :class:`StudentNetConfig` are ``recipes/student.py``'s ``algo``
and ``student``. Each is the one source of its fields' defaults, rules and descriptions
(:class:`~parkour_torchrl.utils.config.Section`); :mod:`parkour_torchrl.configs` stores
the defaults in Hydra's ``ConfigStore``. The recipes' top-level, ``logger``, ``model``
and ``checkpoint`` fields are still checked by a dotted-name schema
(:data:`PPO_TEACHER_SCHEMA`, :data:`STUDENT_SCHEMA`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils.config import (
    MISSING,
    Rule,
    Section,
    boolean,
    check_camera_fits_depth_pipeline,
    lookup,
    non_negative_int,
    non_negative_number,
    one_of,
    open_unit_interval,
    optional,
    positive_int,
    positive_number,
    rule,
    text,
    unit_interval,
    validate_config,
)

__all__ = [
    "DAggerConfig",
    "PPOConfig",
    "PPO_TEACHER_SCHEMA",
    "STUDENT_SCHEMA",
    "StudentNetConfig",
    "check_ppo_teacher_config",
    "check_student_config",
]


@dataclass(frozen=True)
class PPOConfig(Section):
    """The PPO teacher's ``algo``: EP's hyperparameters (``legged_robot_config.py``, ``LeggedRobotCfgPPO``).

    Args:
        max_iterations: PPO iterations of the run (a resumed run counts from its checkpoint's).
        max_minutes: wall-clock budget: stop after the iteration that passes it (checkpoint,
            plot, evaluation as for a finished run); ``null``: none.
        steps_per_env: policy steps per env per iteration.
        epochs: passes over each batch (EP 5).
        num_minibatches: minibatches per epoch; must divide ``env.num_envs * steps_per_env``.
        lr: the actor-critic's Adam learning rate (EP 2e-4), adapted to the KL when ``adaptive_kl``.
        final_lr: a number: the lr falls on a line from ``lr`` to it over ``max_iterations``
            (CleanRL's anneal_lr; needs ``adaptive_kl=false``); EP adapts it to the KL instead.
        adaptive_kl: EP's schedule: the lr is halved or raised 1.5x to keep the KL near ``target_kl``.
        target_kl: the KL the adaptive lr aims at.
        min_lr: the adaptive lr's floor.
        max_lr: the adaptive lr's ceiling.
        gamma: the discount factor.
        lmbda: GAE's lambda.
        clip_epsilon: PPO's clip range.
        entropy_coeff: weight of the policy's entropy bonus.
        critic_coeff: weight of the value loss.
        max_grad_norm: the gradient norm is clipped to this.
        init_action_std: the Gaussian policy's initial standard deviation.
        roa_max_coeff: the regularized online adaptation (ROA) loss's final weight (EP 0.1).
        roa_start: the iteration the ROA loss's weight starts to ramp up at (EP 2000).
        roa_ramp: iterations over which it ramps to ``roa_max_coeff`` (EP 3000).
        history_update_every: the history encoder is fit to the privileged latent every this
            many iterations (EP ``dagger_update_freq`` 20).
        action_delay_from_iteration: EP turns on the one-step action delay after 8000
            iterations of a run from scratch (``delay_update_global_steps = 24 * 8000``); ``null``
            never does. The small CPU runs (100-300 iterations) never get there: the delay is a
            refinement of a policy that already walks.
        history_lr: the history encoder's Adam learning rate.
        velocity_lr: EP: the estimator has its own Adam at 1e-4 and its own gradient clip.
    """

    name: ClassVar[str] = "algo"
    max_iterations: int = field(default=100, metadata=rule(positive_int))
    max_minutes: float | None = field(default=None, metadata=rule(optional(positive_number)))
    steps_per_env: int = field(default=24, metadata=rule(positive_int))
    epochs: int = field(default=5, metadata=rule(positive_int))
    num_minibatches: int = field(default=4, metadata=rule(positive_int))
    lr: float = field(default=2.0e-4, metadata=rule(positive_number))
    final_lr: float | None = field(default=None, metadata=rule(optional(non_negative_number)))
    adaptive_kl: bool = field(default=True, metadata=rule(boolean))
    target_kl: float = field(default=0.01, metadata=rule(positive_number))
    min_lr: float = field(default=1.0e-5, metadata=rule(positive_number))
    max_lr: float = field(default=1.0e-2, metadata=rule(positive_number))
    gamma: float = field(default=0.99, metadata=rule(unit_interval))
    lmbda: float = field(default=0.95, metadata=rule(unit_interval))
    clip_epsilon: float = field(default=0.2, metadata=rule(open_unit_interval))
    entropy_coeff: float = field(default=0.01, metadata=rule(non_negative_number))
    critic_coeff: float = field(default=1.0, metadata=rule(positive_number))
    max_grad_norm: float = field(default=1.0, metadata=rule(positive_number))
    init_action_std: float = field(default=1.0, metadata=rule(positive_number))
    roa_max_coeff: float = field(default=0.1, metadata=rule(non_negative_number))
    roa_start: int = field(default=2000, metadata=rule(non_negative_int))
    roa_ramp: int = field(default=3000, metadata=rule(non_negative_int))
    history_update_every: int = field(default=20, metadata=rule(positive_int))
    action_delay_from_iteration: int | None = field(default=8000, metadata=rule(optional(non_negative_int)))
    history_lr: float = field(default=2.0e-4, metadata=rule(positive_number))
    velocity_lr: float = field(default=1.0e-4, metadata=rule(positive_number))

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.min_lr > self.max_lr:
            raise ConfigError(f"algo.min_lr must be <= algo.max_lr = {self.max_lr}, got {self.min_lr}")
        if self.final_lr is not None and self.adaptive_kl:
            raise ConfigError(f"algo.final_lr anneals a fixed lr: it needs algo.adaptive_kl=false, got final_lr "
                              f"{self.final_lr} with adaptive_kl true")


@dataclass(frozen=True)
class DAggerConfig(Section):
    """The depth student's ``algo``: DAgger against the teacher's labels (EP ``learn_vision``, ``update_depth_actor``).

    Args:
        max_iterations: DAgger iterations of the run.
        max_minutes: wall-clock budget: stop after the iteration that passes it (checkpoint and
            plot as for a finished run); ``null``: none.
        steps_per_env: policy steps per env per iteration: the segment the GRU is unrolled over.
        teacher_act_iterations: the teacher's action steps the envs for the first this many
            iterations (EP learn_vision: ``num_pretrain_iter``, 0 in its committed runner): the
            robots stay on course and the headings within the yaw head's reach while the student is new.
        lr: EP's depth actor Adam.
        max_grad_norm: EP clips the depth actor's and encoder's gradient norm; ``null``: no clip.
        action_coeff: weight of the action loss.
        yaw_coeff: weight of the yaw loss.
        aux_coeff: weight of the actor's auxiliary losses; the MoE layer's importance loss is
            already weighted by the model's ``importance_weight`` (0.1).
        loss_function: ``l2`` (mean squared error), ``l1`` or ``smooth_l1``; EP uses the
            per-step Euclidean norm.
    """

    name: ClassVar[str] = "algo"
    max_iterations: int = field(default=60, metadata=rule(positive_int))
    max_minutes: float | None = field(default=None, metadata=rule(optional(positive_number)))
    steps_per_env: int = field(default=24, metadata=rule(positive_int))
    teacher_act_iterations: int = field(default=10, metadata=rule(non_negative_int))
    lr: float = field(default=1.0e-3, metadata=rule(positive_number))
    max_grad_norm: float | None = field(default=1.0, metadata=rule(optional(positive_number)))
    action_coeff: float = field(default=1.0, metadata=rule(non_negative_number))
    yaw_coeff: float = field(default=1.0, metadata=rule(non_negative_number))
    aux_coeff: float = field(default=1.0, metadata=rule(non_negative_number))
    loss_function: str = field(default="l2", metadata=rule(one_of("l2", "l1", "smooth_l1")))


@dataclass(frozen=True)
class StudentNetConfig(Section):
    """The depth student's own networks (``student``); the rest are the teacher checkpoint's.

    Args:
        hidden_size: the depth GRU's hidden size (EP depth_backbone.py, RecurrentDepthBackbone: 512).
        yaw_threshold: the estimated yaw replaces the oracle heading where |delta_yaw| < this (EP: 0.6).
    """

    name: ClassVar[str] = "student"
    hidden_size: int = field(default=512, metadata=rule(positive_int))
    yaw_threshold: float = field(default=0.6, metadata=rule(positive_number))


_LOGGER: dict[str, Rule] = {
    "logger.kind": one_of("csv", "wandb", "tensorboard"),
    "logger.mode": one_of("offline", "online", "disabled"),
    "logger.project": optional(text),
}

# The PPO teacher recipe's fields outside its sections (conf/ppo_teacher.yaml and the
# model and logger groups), then the algo section's rules (for --help). The env group's
# fields beyond num_envs are checked by ParkourEnvConfig, before any simulation is built.
PPO_TEACHER_SCHEMA: dict[str, Rule] = {
    "seed": non_negative_int,
    "device": text,
    "exp_name": text,
    "resume": optional(text),
    "noise": boolean,
    "torch_threads": optional(positive_int),
    "update_threads": optional(positive_int),
    "env.num_envs": positive_int,
    "checkpoint.every": positive_int,
    **_LOGGER,
    "model.name": text,
    "model.num_experts": positive_int,
    "model.top_k": positive_int,
    "model.importance_weight": non_negative_number,
    "model.load_weight": non_negative_number,
    "model.noisy_gating": boolean,
    **PPOConfig.schema(),
}


def _section(cfg: Mapping[str, Any], section: type[Section]) -> Section | None:
    values = lookup(cfg, section.name)
    return None if values is MISSING else section.from_config(values)


def check_ppo_teacher_config(cfg: Mapping[str, Any]) -> None:
    """Every check of the PPO teacher's settings that needs no env: the schema, the ``algo`` section, across fields.

    Raises:
        ConfigError: naming the first bad field.

    Examples:
        >>> cfg = {"env": {"num_envs": 4}, "algo": {"steps_per_env": 2, "num_minibatches": 3}}
        >>> check_ppo_teacher_config(cfg)
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: algo.num_minibatches must divide env.num_envs * algo.steps_per_env = 8, got 3
    """
    validate_config(cfg, {k: v for k, v in PPO_TEACHER_SCHEMA.items() if not k.startswith("algo.")})
    algo = _section(cfg, PPOConfig)
    num_envs = lookup(cfg, "env.num_envs")
    if algo is not None and num_envs is not MISSING and (num_envs * algo.steps_per_env) % algo.num_minibatches:
        raise ConfigError(f"algo.num_minibatches must divide env.num_envs * algo.steps_per_env = "
                          f"{num_envs * algo.steps_per_env}, got {algo.num_minibatches}")
    experts, top_k = lookup(cfg, "model.num_experts"), lookup(cfg, "model.top_k")
    if MISSING not in (experts, top_k) and top_k > experts:
        raise ConfigError(f"model.top_k must be <= model.num_experts = {experts}, got {top_k}")


# The depth student recipe's fields outside its sections (conf/student.yaml), then the
# algo and student sections' rules (for --help). The model is the teacher checkpoint's;
# the env group's fields are checked by ParkourEnvConfig, as for the teacher.
STUDENT_SCHEMA: dict[str, Rule] = {
    "seed": non_negative_int,
    "device": text,
    "exp_name": text,
    "teacher": optional(text),
    "teacher_physics": one_of("privileged", "history"),
    "resume": optional(text),
    "noise": boolean,
    "depth_mode": one_of("train", "deploy"),
    "torch_threads": optional(positive_int),
    "update_threads": optional(positive_int),
    "env.num_envs": positive_int,
    "checkpoint.every": positive_int,
    **_LOGGER,
    **StudentNetConfig.schema(),
    **DAggerConfig.schema(),
}


def check_student_config(cfg: Mapping[str, Any]) -> None:
    """Every check of the student recipe's settings that needs no env and no checkpoint.

    Raises:
        ConfigError: naming the first bad field.

    Examples:
        >>> check_student_config({"algo": {"lr": 0}})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: algo.lr must be a finite number > 0, got 0
    """
    sections = (StudentNetConfig, DAggerConfig)
    prefixes = tuple(f"{section.name}." for section in sections)
    validate_config(cfg, {k: v for k, v in STUDENT_SCHEMA.items() if not k.startswith(prefixes)})
    for section in sections:
        _section(cfg, section)
    camera = lookup(cfg, "env.depth_camera")
    if camera is not MISSING and camera in (None, False):
        raise ConfigError(f"env.depth_camera must be true or a camera config (the student sees depth), got {camera!r}")
    if isinstance(camera, Mapping):
        check_camera_fits_depth_pipeline(camera)
