"""The recipes' structured configs: the config dataclasses' defaults in Hydra's ``ConfigStore``.

Each YAML file in ``conf/`` starts from a dataclass's defaults and lists only what
differs: ``conf/env/*.yaml`` from ``base_parkour_env``
(:class:`~parkour_torchrl.envs.ParkourEnvConfig`, its terrain, randomisation and
curriculum expanded so that every field can be set from the command line),
``conf/algo/*.yaml`` from ``base_ppo`` (:class:`~parkour_torchrl.utils.recipe_config.PPOConfig`),
``conf/model/*.yaml`` from ``base_mlp``, ``base_moe`` and ``base_custom``
(:data:`~parkour_torchrl.utils.recipe_config.MODEL_CONFIGS`), ``conf/logger/*.yaml`` from
``base_logger`` (:class:`~parkour_torchrl.utils.recipe_config.LoggerConfig`), and each
recipe's own file from its ``base_<recipe>`` node: the top-level fields of
``conf/ppo_teacher.yaml`` and ``conf/student.yaml`` with their ``distributed``,
``checkpoint`` (and the student's ``algo`` and ``student``) sections, and
:class:`EvaluateConfig`, :class:`ExportConfig`, :class:`AnalyzeExpertsConfig` for
``conf/evaluate.yaml``, ``export.yaml`` and ``analyze_experts.yaml``.

The nodes hold the defaults untyped: the dataclass checks type and range when it is
built from the composed config, with one line naming the field (OmegaConf's own typing
would turn ``algo.adaptive_kl=1`` into ``true`` and refuse ``noise=maybe`` with a
traceback-like report before the recipe could name it). :data:`RECIPE_SECTIONS` is what
each recipe's ``--help`` describes its fields from.

Call :func:`register_configs` before composing ``conf/`` (the recipes do it on import).

Examples:
    >>> register_configs()
    >>> from hydra.core.config_store import ConfigStore
    >>> ConfigStore.instance().load("algo/base_ppo.yaml").node.lr
    0.0002
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from parkour_torchrl.deploy.export import EXPORT_FORMATS
from parkour_torchrl.envs.config import ParkourEnvConfig
from parkour_torchrl.envs.randomization import Randomization
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.locomotion import LEVELS
from parkour_torchrl.terrain import TerrainConfig
from parkour_torchrl.terrain.curriculum import Curriculum
from parkour_torchrl.utils.config import (
    Section,
    boolean,
    non_negative_int,
    one_of,
    optional,
    plain,
    positive_int,
    positive_number,
    rule,
    text,
)
from parkour_torchrl.utils.recipe_config import (
    MODEL_CONFIGS,
    CheckpointConfig,
    CustomModelConfig,
    DAggerConfig,
    DistributedConfig,
    LoggerConfig,
    MLPModelConfig,
    MoEModelConfig,
    PPOConfig,
    StudentNetConfig,
    StudentRunConfig,
    TeacherRunConfig,
)

__all__ = [
    "AnalyzeExpertsConfig",
    "EvaluateConfig",
    "ExportConfig",
    "RECIPE_SECTIONS",
    "STUDENT_SECTIONS",
    "TEACHER_SECTIONS",
    "env_defaults",
    "field_names",
    "register_configs",
    "unknown_override",
]

#: Fields of ParkourEnvConfig that a recipe sets itself (from its own ``device`` and ``seed``).
RECIPE_SET_ENV_FIELDS = ("device", "seed")


def _checkpoint_path(example: str) -> Any:
    def check(value: Any) -> str | None:
        return None if isinstance(value, str) and value else f"a checkpoint path ({example})"

    return check


def _unique_list(choices: tuple[str, ...]) -> Any:
    def check(value: Any) -> str | None:
        allowed = f"a non-empty list of {choices} without repeats"
        if not isinstance(value, (list, tuple)) or not value:
            return allowed
        return None if all(v in choices for v in value) and len(set(value)) == len(value) else allowed

    return check


def _formats(value: Any) -> str | None:
    ok = isinstance(value, (list, tuple)) and len(value) > 0 and all(v in EXPORT_FORMATS for v in value)
    return None if ok else f"a non-empty list of {EXPORT_FORMATS}"


#: The evaluations ``suite`` may list, in the order they run.
SUITES: tuple[str, ...] = ("locomotion", "parkour", "box")
#: The smallest video frame side: below it the MP4 writer cannot open (1 px) and nothing is visible anyway.
MIN_VIDEO_SIDE = 16


def _video_size(value: Any) -> str | None:
    ok = isinstance(value, (list, tuple)) and len(value) == 2 \
        and all(positive_int(v) is None and v >= MIN_VIDEO_SIDE for v in value)
    return None if ok else f"[width, height] in pixels, two integers >= {MIN_VIDEO_SIDE}"


@dataclass(frozen=True)
class EvaluateConfig(Section):
    """``recipes/evaluate.py``: a deterministic evaluation of a checkpoint against zero actions (``conf/evaluate.yaml``).

    Args:
        checkpoint: required: a checkpoint written by recipes/ppo_teacher.py or recipes/student.py.
        suite: any of locomotion, parkour and box, run in this order.
        seed: the envs' seed (randomisation, commands, pushes, noise): the same for policy and baseline.
        seconds: locomotion and parkour: evaluated episode length (s).
        noise: locomotion and parkour: paper Table II observation noise and contact flips on the actor's inputs.
        num_envs: locomotion: null is the training env's env.num_envs.
        levels: locomotion: initial: the env's own initial rows (small.yaml: all on row 0); spread:
            every row of each column.
        per_tile: parkour: envs on every (terrain type, difficulty row) tile of the training grid.
        trials: box (the paper's box test on make_box_course(box_height), the run's randomisation):
            trials, one env each.
        box_height: box: m (paper: 32 cm).
        box_time_limit: box: s to get on top, down the far side and to the final goal, 6.5 m from the
            spawn (at the slowest command, 0.3 m/s, 21.7 s).
        disable_noise: box: false: the deployment's observation noise and contact flips on (as on the
            robot); true: noise-free.
        baselines: false: leave out zero actions and, for a student, its teacher: they are the same
            for every checkpoint of a run at the same seed, so a run's snapshots need them once
            (the checkpoint's own ablation, constant depth or flat scandots, stays).
        video: box_trial.mp4: the first policy's trial video_trial to its end, chase camera
            (MUJOCO_GL=egl); or --video.
        video_trial: which box trial the video films.
        video_size: the camera frame (the depth image and MoE gates are drawn beside it).
        device: cpu, cuda or cuda:<index>.
        torch_threads: intra-op threads of torch on CPU; null: torch's default.
    """

    checkpoint: str | None = field(default=None, metadata=rule(_checkpoint_path(
        "outputs/ppo_teacher/<model>/<time>/checkpoints/last.pt")))
    suite: list[str] = field(default_factory=lambda: list(SUITES), metadata=rule(_unique_list(SUITES)))
    seed: int = field(default=0, metadata=rule(non_negative_int))
    seconds: float = field(default=10.0, metadata=rule(positive_number))
    noise: bool = field(default=False, metadata=rule(boolean))
    num_envs: int | None = field(default=None, metadata=rule(optional(positive_int)))
    levels: str = field(default="initial", metadata=rule(one_of(*LEVELS)))
    per_tile: int = field(default=4, metadata=rule(positive_int))
    trials: int = field(default=20, metadata=rule(positive_int))
    box_height: float = field(default=0.32, metadata=rule(positive_number))
    box_time_limit: float = field(default=30.0, metadata=rule(positive_number))
    disable_noise: bool = field(default=False, metadata=rule(boolean))
    baselines: bool = field(default=True, metadata=rule(boolean))
    video: bool = field(default=False, metadata=rule(boolean))
    video_trial: int = field(default=0, metadata=rule(non_negative_int))
    video_size: list[int] = field(default_factory=lambda: [480, 360], metadata=rule(_video_size))
    device: str = "cpu"  # resolve_device checks it against the machine
    torch_threads: int | None = field(default=1, metadata=rule(optional(positive_int)))

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.video and "box" not in self.suite:
            raise ConfigError(f"video=true films a box trial: suite must include box, got {list(self.suite)}")
        if self.video and self.video_trial >= self.trials:
            raise ConfigError(f"video_trial must be below trials={self.trials}, got {self.video_trial}")


@dataclass(frozen=True)
class ExportConfig(Section):
    """``recipes/export.py``: a trained policy as self-contained artifacts, their round trip checked (``conf/export.yaml``).

    Args:
        checkpoint: required: a recipes/student.py or recipes/ppo_teacher.py checkpoint (or a weights-only copy).
        policy: auto: the checkpoint's own kind; student; teacher (a student checkpoint stores its teacher).
        formats: any of torchscript, torch_export and onnx; onnx needs the onnx, onnxscript and
            onnxruntime packages.
        check_steps: policy steps whose inputs are recorded (a plain-MuJoCo box run for a student, the
            env for a teacher) for the round-trip check.
        tolerance: the largest allowed |artifact - eager| over every output of every recorded step.
        seed: the seed of torch and of the recorded run.
        torch_threads: intra-op threads of torch; null: torch's default.
    """

    checkpoint: str | None = field(default=None, metadata=rule(_checkpoint_path(
        "outputs/student/<time>/checkpoints/last.pt")))
    policy: str = field(default="auto", metadata=rule(one_of("auto", "student", "teacher")))
    formats: list[str] = field(default_factory=lambda: list(EXPORT_FORMATS), metadata=rule(_formats))
    check_steps: int = field(default=50, metadata=rule(positive_int))
    tolerance: float = field(default=1.0e-5, metadata=rule(positive_number))
    seed: int = field(default=0, metadata=rule(non_negative_int))
    torch_threads: int | None = field(default=1, metadata=rule(optional(positive_int)))


@dataclass(frozen=True)
class AnalyzeExpertsConfig(Section):
    """``recipes/analyze_experts.py``: the expert analysis of a MoE checkpoint, paper Sec. IV, Fig. 4 (``conf/analyze_experts.yaml``).

    Args:
        checkpoint: required: a checkpoint of recipes/ppo_teacher.py model=moe, or of its student.
        seconds: rollout on the training env (s), one episode per env, deterministic actions.
        num_envs: null: the training env's env.num_envs.
        levels: initial: the env's own initial rows; spread: every row of each column.
        seed: the env's seed, for both rollouts.
        box_height: the box trial: make_box_course(box_height), the paper's 32 cm box.
        box_envs: robots on the box course (the one that gets farthest is plotted).
        box_seconds: length of the box trial (s).
        attribution_tokens: tokens of the training rollout sampled for its attribution; null: all.
        dead_fraction: nearly dead: a token share below dead_fraction / num_experts.
        noise: paper Table II observation noise and contact flips on the actor's inputs.
        device: cpu, cuda or cuda:<index>.
        torch_threads: intra-op threads of torch on CPU; null: torch's default.
    """

    checkpoint: str | None = field(default=None, metadata=rule(_checkpoint_path(
        "outputs/ppo_teacher/moe/<time>/checkpoints/last.pt")))
    seconds: float = field(default=10.0, metadata=rule(positive_number))
    num_envs: int | None = field(default=None, metadata=rule(optional(positive_int)))
    levels: str = field(default="initial", metadata=rule(one_of(*LEVELS)))
    seed: int = field(default=0, metadata=rule(non_negative_int))
    box_height: float = field(default=0.32, metadata=rule(positive_number))
    box_envs: int = field(default=4, metadata=rule(positive_int))
    box_seconds: float = field(default=8.0, metadata=rule(positive_number))
    attribution_tokens: int | None = field(default=8192, metadata=rule(optional(positive_int)))
    dead_fraction: float = field(default=0.1, metadata=rule(positive_number))
    noise: bool = field(default=False, metadata=rule(boolean))
    device: str = "cpu"  # resolve_device checks it against the machine
    torch_threads: int | None = field(default=1, metadata=rule(optional(positive_int)))


_ENV_SECTIONS: dict[str, Any] = {
    "env": ParkourEnvConfig, "env.terrain": TerrainConfig, "env.randomization": Randomization,
    "env.curriculum": Curriculum,
}
_RUN_SECTIONS: dict[str, Any] = {"logger": LoggerConfig, "distributed": DistributedConfig, "checkpoint": CheckpointConfig}
#: Dotted prefix (``""``: the top level) -> the class (or classes, one per group option) whose
#: docstring describes, and whose field metadata checks, the fields under it.
TEACHER_SECTIONS: dict[str, Any] = {"": TeacherRunConfig, "algo": PPOConfig, "model": MODEL_CONFIGS,
                                    **_RUN_SECTIONS, **_ENV_SECTIONS}
STUDENT_SECTIONS: dict[str, Any] = {"": StudentRunConfig, "algo": DAggerConfig, "student": StudentNetConfig,
                                    **_RUN_SECTIONS, **_ENV_SECTIONS}
#: Each config of ``conf/`` (its name) -> the sections its ``--help`` describes.
RECIPE_SECTIONS: dict[str, dict[str, Any]] = {
    "ppo_teacher": TEACHER_SECTIONS, "student": STUDENT_SECTIONS, "evaluate": {"": EvaluateConfig},
    "export": {"": ExportConfig}, "analyze_experts": {"": AnalyzeExpertsConfig},
}


def field_names(config: type) -> tuple[str, ...]:
    """The init fields of dataclass ``config``, in order: a recipe's options.

    Examples:
        >>> field_names(ExportConfig)[:3]
        ('checkpoint', 'policy', 'formats')
    """
    return tuple(f.name for f in dataclasses.fields(config) if f.init)


def unknown_override(argv: list[str], config: type) -> str | None:
    """The first command-line override of a key that the top-level dataclass ``config`` lacks, else ``None``.

    Hydra's own message for it spans several lines; a recipe names it in one. Hydra's own
    settings (``hydra.*``, ``+hydra/...``) and flags pass.

    Examples:
        >>> unknown_override(["seconds=2", "hydra.run.dir=/tmp/x", "--cfg", "job"], AnalyzeExpertsConfig) is None
        True
        >>> unknown_override(["+secs=2"], AnalyzeExpertsConfig)
        'secs'
    """
    known = set(field_names(config))
    for override in argv:
        if override.startswith("-") or "=" not in override:
            continue
        key = override.split("=", 1)[0].lstrip("+~").split(".", 1)[0].split("/", 1)[0]
        if key != "hydra" and key not in known:
            return key
    return None


def env_defaults() -> dict[str, Any]:
    """The env group's base: :class:`ParkourEnvConfig`'s defaults, its nested settings expanded.

    ``terrain`` is :class:`TerrainConfig`'s fields (``None``, the default, is that grid),
    ``randomization`` :class:`Randomization`'s, ``curriculum`` :class:`Curriculum`'s; the
    recipe's own ``device`` and ``seed`` are left out.

    Examples:
        >>> node = env_defaults()
        >>> node["num_envs"], node["randomization"]["com_offset"], node["curriculum"]["max_init_level"]
        (16, [-0.2, 0.2], 5)
        >>> ParkourEnvConfig(**node) == ParkourEnvConfig()
        True
    """
    built = ParkourEnvConfig().to_kwargs()  # the defaults as the config holds them, nested ones filled in
    return {key: plain(value) for key, value in built.items() if key not in RECIPE_SET_ENV_FIELDS}


def _run_node(top: type[Section], **sections: Mapping[str, Any]) -> dict[str, Any]:
    return {**top.defaults(), "distributed": DistributedConfig.defaults(), "checkpoint": CheckpointConfig.defaults(),
            **sections}


def register_configs() -> None:
    """Stores the config dataclasses' defaults in Hydra's ``ConfigStore`` (again: the same nodes)."""
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    store.store(group="env", name="base_parkour_env", node=env_defaults())
    store.store(group="algo", name="base_ppo", node=PPOConfig.defaults())
    store.store(group="logger", name="base_logger", node=LoggerConfig.defaults())
    store.store(group="model", name="base_mlp", node=MLPModelConfig.defaults())
    store.store(group="model", name="base_moe", node=MoEModelConfig.defaults())
    store.store(group="model", name="base_custom", node=CustomModelConfig.defaults())
    store.store(name="base_ppo_teacher", node=_run_node(TeacherRunConfig))
    store.store(name="base_student", node=_run_node(StudentRunConfig, algo=DAggerConfig.defaults(),
                                                    student=StudentNetConfig.defaults()))
    store.store(name="base_evaluate", node=EvaluateConfig.defaults())
    store.store(name="base_export", node=ExportConfig.defaults())
    store.store(name="base_analyze_experts", node=AnalyzeExpertsConfig.defaults())
