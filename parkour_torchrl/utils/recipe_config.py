"""The training recipes' configs as dataclasses, and their checks before anything is built.

:class:`TeacherRunConfig` and :class:`PPOConfig` are ``recipes/ppo_teacher.py``'s top level
and ``algo`` (its defaults are EP's, ``conf/algo/paper.yaml``; ``conf/algo/small.yaml``
lists the CPU preset's departures); :class:`StudentRunConfig`, :class:`DAggerConfig` and
:class:`StudentNetConfig` are ``recipes/student.py``'s top level, ``algo`` and
``student``; both share :class:`LoggerConfig` (``conf/logger/*.yaml``),
:class:`DistributedConfig` and :class:`CheckpointConfig`, and the teacher's ``model``
group is one of :data:`MODEL_CONFIGS` (``conf/model/*.yaml``). Each is the one source of
its fields' defaults, rules and descriptions
(:class:`~parkour_torchrl.utils.config.Section`); :mod:`parkour_torchrl.configs` stores
the defaults in Hydra's ``ConfigStore``, and :func:`check_ppo_teacher_config` and
:func:`check_student_config` build them from the composed config.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.utils.config import (
    Section,
    boolean,
    check_camera_fits_depth_pipeline,
    non_negative_int,
    non_negative_number,
    one_of,
    open_unit_interval,
    optional,
    positive_int,
    positive_number,
    require,
    rule,
    text,
    unit_interval,
)

__all__ = [
    "CheckpointConfig",
    "CustomModelConfig",
    "DAggerConfig",
    "DistributedConfig",
    "LoggerConfig",
    "MLPModelConfig",
    "MODEL_CONFIGS",
    "MoEModelConfig",
    "PPOConfig",
    "StudentNetConfig",
    "RunConfig",
    "StudentRunConfig",
    "TeacherRunConfig",
    "build_sections",
    "check_ppo_teacher_config",
    "check_student_config",
    "model_config_class",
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

    key: ClassVar[str] = "algo"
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
        max_iterations: DAgger iterations of the run at most (by default a bound the budget
            below reaches first: some 3,000 iterations fit in 55 minutes on 2 CPU cores).
        max_minutes: wall-clock budget: stop after the iteration that passes it (checkpoint and
            plot as for a finished run); ``null``: none. 55 by default: a student's CNN
            needs thousands of iterations to tell the terrain apart (docs/student.md), and
            the 60 iterations of a fixed count (10 minutes) left it blind.
        steps_per_env: policy steps per env per iteration: the segment the GRU is unrolled over.
        teacher_act_iterations: the teacher's action steps the envs for the first this many
            iterations (EP learn_vision: ``num_pretrain_iter``, 0 in its committed runner): the
            robots stay on course and the headings within the yaw head's reach while the student is new.
        lr: EP's depth actor Adam.
        image_lr: the depth CNN's own Adam learning rate (its ``Linear(62400, 128)`` is 8.0M of the
            student's 10.5M weights); null: ``lr`` for everything (EP). At EP's 1e-3 the CNN's codes
            went to the ELU floor within 400 iterations on CPU and stayed there, the student blind
            for good; at 1e-4 they stayed apart (docs/student.md, "The camera").
        max_grad_norm: EP clips the depth actor's and encoder's gradient norm; ``null``: no clip.
        action_coeff: weight of the action loss.
        yaw_coeff: weight of the yaw loss.
        aux_coeff: weight of the actor's auxiliary losses; the MoE layer's importance loss is
            already weighted by the model's ``importance_weight`` (0.1).
        loss_function: ``l2`` (mean squared error), ``l1`` or ``smooth_l1``; EP uses the
            per-step Euclidean norm.
    """

    key: ClassVar[str] = "algo"
    max_iterations: int = field(default=100_000, metadata=rule(positive_int))
    max_minutes: float | None = field(default=55.0, metadata=rule(optional(positive_number)))
    steps_per_env: int = field(default=24, metadata=rule(positive_int))
    teacher_act_iterations: int = field(default=10, metadata=rule(non_negative_int))
    lr: float = field(default=1.0e-3, metadata=rule(positive_number))
    image_lr: float | None = field(default=1.0e-4, metadata=rule(optional(positive_number)))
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

    key: ClassVar[str] = "student"
    hidden_size: int = field(default=512, metadata=rule(positive_int))
    yaw_threshold: float = field(default=0.6, metadata=rule(positive_number))


def _module_list(value: Any) -> str | None:
    # the user's modules, as utils.imports.import_modules takes them
    ok = isinstance(value, (list, tuple)) and all(isinstance(v, str) and v for v in value)
    return None if ok else "a list of modules or Python files"


@dataclass(frozen=True)
class RunConfig(Section):
    """The top-level fields every training recipe has (:class:`TeacherRunConfig`, :class:`StudentRunConfig`).

    Args:
        imports: your modules or .py files, imported first: e.g. a terrain type registered by
            name (examples/custom_terrain_type.py).
        seed: the seed of torch and of the envs (rank ``r`` of a distributed run adds ``r``).
        device: ``cpu``, ``cuda`` or ``cuda:<index>``.
        exp_name: the run's name in its loggers.
        resume: a checkpoint (.../checkpoints/last.pt) to continue from: its config, these
            overrides on top, in its run folder.
        noise: paper Table II noise and contact flips on the actor's observations.
        torch_threads: intra-op threads of torch on CPU (the simulation has its own); null: torch's default.
        update_threads: intra-op threads during the update on CPU, while the simulation is idle;
            null: torch_threads.
    """

    key: ClassVar[str] = ""
    imports: list[str] = field(default_factory=list, metadata=rule(_module_list))
    seed: int = field(default=0, metadata=rule(non_negative_int))
    device: str = field(default="cpu", metadata=rule(text))
    exp_name: str = field(default="run", metadata=rule(text))
    resume: str | None = field(default=None, metadata=rule(optional(text)))
    noise: bool = field(default=True, metadata=rule(boolean))
    torch_threads: int | None = field(default=1, metadata=rule(optional(positive_int)))
    update_threads: int | None = field(default=2, metadata=rule(optional(positive_int)))


@dataclass(frozen=True)
class TeacherRunConfig(RunConfig):
    """``recipes/ppo_teacher.py``'s own fields (the top level of ``conf/ppo_teacher.yaml``): :class:`RunConfig`'s.

    Args:
        update_threads: intra-op threads during the PPO update on CPU, while the simulation is idle
            (2,660 -> 3,210 env steps/s on 2 idle cores; on a loaded machine use 1); null: torch_threads.
    """

    exp_name: str = field(default="ppo_teacher_${model.name}", metadata=rule(text))


@dataclass(frozen=True)
class StudentRunConfig(RunConfig):
    """``recipes/student.py``'s own fields (the top level of ``conf/student.yaml``): :class:`RunConfig`'s and the teacher's.

    Args:
        teacher: a teacher checkpoint (recipes/ppo_teacher.py's checkpoints/last.pt or a weights-only
            copy); null: the newest under outputs/ppo_teacher, else pretrained/teacher_moe_cpu.pt.
        teacher_physics: the labelling teacher's physics latent: privileged (priv_phys, how it was
            trained to act) or history (its ROA history encoder, as EP labels; sound once ROA has
            run, EP's 2000 iterations on).
        resume: a student checkpoint to continue from: its config (and its teacher, stored in it),
            these overrides on top, in its run folder.
        noise: paper Table II noise and contact flips on the proprio the student reads.
        depth_mode: the depth pipeline's mode: train (EP's noisy depth for DAgger) or deploy.
        torch_threads: intra-op threads of torch on CPU, the student's CNN in the collection (the
            simulation has its own); null: torch's default.
        update_threads: intra-op threads during the DAgger update on CPU, while the simulation is idle;
            null: torch_threads. 2 and 2 against 1 and null on 2 idle cores: 307-397 against 246-293 env
            steps/s (docs/student.md); on a machine shared with other jobs use 1 and 1 (2 ran the update
            2.3-3.5x slower there).
    """

    exp_name: str = field(default="student", metadata=rule(text))
    teacher: str | None = field(default=None, metadata=rule(optional(text)))
    teacher_physics: str = field(default="privileged", metadata=rule(one_of("privileged", "history")))
    depth_mode: str = field(default="train", metadata=rule(one_of("train", "deploy")))
    torch_threads: int | None = field(default=2, metadata=rule(optional(positive_int)))


@dataclass(frozen=True)
class DistributedConfig(Section):
    """``distributed``: read under ``torchrun`` only; every rank steps its own ``env.num_envs`` envs, rank 0 logs and checkpoints.

    Args:
        timeout_s: how long a collective waits for the other ranks before the job ends with an error.
        verify_every: log dist/parameter_spread (max |param - rank 0's|, 0 when in sync) every this
            many iterations; null never.
    """

    key: ClassVar[str] = "distributed"
    timeout_s: float = field(default=600, metadata=rule(positive_number))
    verify_every: int | None = field(default=10, metadata=rule(optional(positive_int)))


@dataclass(frozen=True)
class CheckpointConfig(Section):
    """``checkpoint``: how often a training run writes its checkpoints.

    Args:
        every: the teacher: checkpoints/iter_<n>.pt every this many iterations (last.pt after every
            iteration); the student: last.pt and student.pt every this many iterations.
        snapshot_every: iter_<n>.pt every this many iterations, a multiple of ``every``; null:
            ``every``. The student's resumable checkpoint is 133 MB: at its ``every`` (10) a
            55-minute run kept 183 of them, 23 GB.
    """

    key: ClassVar[str] = "checkpoint"
    every: int = field(default=50, metadata=rule(positive_int))
    snapshot_every: int | None = field(default=None, metadata=rule(optional(positive_int)))

    @property
    def snapshot_cadence(self) -> int:
        """The iterations between two ``iter_<n>.pt``.

        Examples:
            >>> CheckpointConfig(every=10, snapshot_every=500).snapshot_cadence, CheckpointConfig().snapshot_cadence
            (500, 50)
        """
        return self.snapshot_every or self.every


@dataclass(frozen=True)
class LoggerConfig(Section):
    """``logger`` (``conf/logger/*.yaml``): where a training run's scalars go; the CSV log is always written.

    Args:
        kind: csv (run_dir/csv/<exp_name>/scalars/<metric>.csv), tensorboard (run_dir/tensorboard/<exp_name>;
            needs ``pip install -e .[tensorboard]``) or wandb (Weights & Biases, next to the CSV log).
        mode: W&B's mode: offline (no network), online (synced) or disabled.
        project: the W&B project.
    """

    key: ClassVar[str] = "logger"
    kind: str = field(default="csv", metadata=rule(one_of("csv", "wandb", "tensorboard")))
    mode: str = field(default="disabled", metadata=rule(one_of("offline", "online", "disabled")))
    project: str | None = field(default=None, metadata=rule(optional(text)))


@dataclass(frozen=True)
class MLPModelConfig(Section):
    """``model`` of a sequential MLP actor, a baseline of paper Table I (``conf/model/mlp_*.yaml``).

    Args:
        name: the actor of the model zoo: mlp_small, mlp_medium, mlp_large or mlp_xl (their
            layouts in parkour_torchrl.modules.MLP_HIDDEN), moe, or custom.
    """

    key: ClassVar[str] = "model"
    name: str = field(metadata=rule(text))


@dataclass(frozen=True)
class MoEModelConfig(Section):
    """``model=moe``: the sparse MoE actor of paper Table I, Linear 512, Linear 256, MoE 256->256 (top 4 of 16), Linear 256.

    Args:
        name: the actor of the model zoo: mlp_small, mlp_medium, mlp_large or mlp_xl (their
            layouts in parkour_torchrl.modules.MLP_HIDDEN), moe, or custom.
        num_experts: experts of the MoE layer.
        top_k: experts each token is routed to; at most ``num_experts``.
        importance_weight: weight of the importance loss that balances the experts' gate mass
            (Shazeer et al. 2017).
        load_weight: weight of the load loss that balances the experts' token counts.
        noisy_gating: the router's learned noise on its logits while training (Shazeer et al. 2017).
        noise_activation: what makes the router's noise scale positive: softplus or exp.
    """

    key: ClassVar[str] = "model"
    name: str = field(default="moe", metadata=rule(text))
    num_experts: int = field(default=16, metadata=rule(positive_int))
    top_k: int = field(default=4, metadata=rule(positive_int))
    importance_weight: float = field(default=0.1, metadata=rule(non_negative_number))
    load_weight: float = field(default=0.0, metadata=rule(non_negative_number))
    noisy_gating: bool = field(default=True, metadata=rule(boolean))
    noise_activation: str = field(default="softplus", metadata=rule(text))

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.top_k > self.num_experts:
            raise ConfigError(f"model.top_k must be <= model.num_experts = {self.num_experts}, got {self.top_k}")


@dataclass(frozen=True)
class CustomModelConfig(Section):
    """``model=custom``: your own actor network, defined outside the package (examples/custom_actor.py).

    Its spec is saved in the checkpoints, so evaluation, export and the student rebuild it
    (:meth:`~parkour_torchrl.modules.teacher.TeacherModel.from_actor_spec` checks it).

    Args:
        name: the actor of the model zoo: mlp_small, mlp_medium, mlp_large or mlp_xl (their
            layouts in parkour_torchrl.modules.MLP_HIDDEN), moe, or custom.
        network: "<module or file.py>:<class>": an nn.Module from the 591-wide actor input to the
            12 action means.
        network_kwargs: its keyword arguments, e.g. model.network_kwargs="{width: 128, blocks: 2}".
    """

    key: ClassVar[str] = "model"
    name: str = field(default="custom", metadata=rule(text))
    network: str | None = None
    network_kwargs: dict[str, Any] | None = None


#: The ``model`` group's dataclasses: MLP options, the MoE and your own network.
MODEL_CONFIGS: tuple[type[Section], ...] = (MLPModelConfig, MoEModelConfig, CustomModelConfig)


def model_config_class(values: Mapping[str, Any]) -> type[Section]:
    """The dataclass of a ``model`` group's values, by its ``name``: ``moe``, ``custom``, else an MLP.

    Examples:
        >>> model_config_class({"name": "moe"}).__name__, model_config_class({"name": "mlp_small"}).__name__
        ('MoEModelConfig', 'MLPModelConfig')
    """
    name = values.get("name") if isinstance(values, Mapping) else None
    return {"moe": MoEModelConfig, "custom": CustomModelConfig}.get(name, MLPModelConfig)


def build_sections(cfg: Mapping[str, Any], top: type[Section],
                   sections: Mapping[str, Any], *, skip: tuple[str, ...] = ("env", "hydra")) -> dict[str, Section]:
    """The dataclasses of a composed recipe config: its top level (``top``) and each section it has.

    A section's class may be a function of its values (:func:`model_config_class`). An
    absent section is skipped, absent fields keep their defaults, an unknown top-level
    field or section field fails; ``skip``'s sections are checked elsewhere (``env`` by
    :class:`~parkour_torchrl.envs.ParkourEnvConfig`, when the env is built).

    Returns:
        Section key (``""`` for the top level) -> its dataclass.

    Raises:
        ConfigError: naming the first bad field.

    Examples:
        >>> built = build_sections({"seed": 3, "checkpoint": {"every": 5}}, TeacherRunConfig,
        ...                        {"checkpoint": CheckpointConfig})
        >>> built[""].seed, built["checkpoint"].every
        (3, 5)
        >>> build_sections({"sede": 3}, TeacherRunConfig, {})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: no setting 'sede'; expected some of ['device', 'exp_name', 'imports', 'noise', 'resume', 'seed', 'torch_threads', 'update_threads'] or a section of ['env', 'hydra']
    """
    if hasattr(cfg, "_metadata"):  # an OmegaConf node: its plain values, interpolations resolved
        from omegaconf import OmegaConf

        cfg = OmegaConf.to_container(cfg, resolve=True)
    own = {key: value for key, value in cfg.items() if key not in sections and key not in skip}
    known = {f.name for f in dataclasses.fields(top) if f.init}
    for key in own:
        if key not in known:
            raise ConfigError(f"no setting {key!r}; expected some of {sorted(known)} "
                              f"or a section of {sorted({*sections, *skip})}")
    built: dict[str, Section] = {"": top.from_config(own)}
    for key, cls in sections.items():
        if key in cfg:
            section = cls if isinstance(cls, type) else cls(cfg[key])
            built[key] = section.from_config(cfg[key])
    return built


def _check_num_envs(cfg: Mapping[str, Any]) -> int | None:
    env = cfg.get("env")
    if not isinstance(env, Mapping) or "num_envs" not in env:
        return None
    return require("env.num_envs", env["num_envs"], positive_int)


#: ``recipes/ppo_teacher.py``'s sections besides ``env`` (section key -> its dataclass, or the function that picks it).
TEACHER_RECIPE_SECTIONS: dict[str, Any] = {
    "model": model_config_class, "algo": PPOConfig, "logger": LoggerConfig, "distributed": DistributedConfig,
    "checkpoint": CheckpointConfig,
}
#: ``recipes/student.py``'s sections besides ``env``.
STUDENT_RECIPE_SECTIONS: dict[str, Any] = {
    "algo": DAggerConfig, "student": StudentNetConfig, "logger": LoggerConfig, "distributed": DistributedConfig,
    "checkpoint": CheckpointConfig,
}


def check_ppo_teacher_config(cfg: Mapping[str, Any]) -> dict[str, Section]:
    """Every check of the PPO teacher's settings that needs no env: its dataclasses, then across fields.

    Returns:
        The built dataclasses (:func:`build_sections`).

    Raises:
        ConfigError: naming the first bad field.

    Examples:
        >>> cfg = {"env": {"num_envs": 4}, "algo": {"steps_per_env": 2, "num_minibatches": 3}}
        >>> check_ppo_teacher_config(cfg)
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: algo.num_minibatches must divide env.num_envs * algo.steps_per_env = 8, got 3
    """
    num_envs = _check_num_envs(cfg)
    built = build_sections(cfg, TeacherRunConfig, TEACHER_RECIPE_SECTIONS)
    algo = built.get("algo")
    if algo is not None and num_envs is not None and (num_envs * algo.steps_per_env) % algo.num_minibatches:
        raise ConfigError(f"algo.num_minibatches must divide env.num_envs * algo.steps_per_env = "
                          f"{num_envs * algo.steps_per_env}, got {algo.num_minibatches}")
    return built


def check_student_config(cfg: Mapping[str, Any]) -> dict[str, Section]:
    """Every check of the student recipe's settings that needs no env and no checkpoint.

    Returns:
        The built dataclasses (:func:`build_sections`).

    Raises:
        ConfigError: naming the first bad field.

    Examples:
        >>> check_student_config({"algo": {"lr": 0}})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: algo.lr must be a finite number > 0, got 0
    """
    _check_num_envs(cfg)
    built = build_sections(cfg, StudentRunConfig, STUDENT_RECIPE_SECTIONS)
    env = cfg.get("env")
    checkpoint = built.get("checkpoint", CheckpointConfig())
    if checkpoint.snapshot_cadence % checkpoint.every:  # the student saves only every `every` iterations
        raise ConfigError(f"checkpoint.snapshot_every must be a multiple of checkpoint.every ({checkpoint.every}), "
                          f"got {checkpoint.snapshot_every}")
    if isinstance(env, Mapping) and "depth_camera" in env:
        camera = env["depth_camera"]
        if camera in (None, False):
            raise ConfigError(f"env.depth_camera must be true or a camera config (the student sees depth), got {camera!r}")
        if isinstance(camera, Mapping):
            check_camera_fits_depth_pipeline(camera)
    return built
