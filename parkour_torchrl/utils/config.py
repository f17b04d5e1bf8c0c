"""Configuration checks that run before anything expensive is built, and resume's config merge.

A recipe's settings are checked against a *schema*: a mapping from dotted field
names to rules. A rule is a small callable that returns ``None`` for a good value and
otherwise a phrase saying what is allowed; :func:`validate_config` turns the first
failure into a :class:`~parkour_torchrl.errors.ConfigError` naming the field, the
allowed range and the value. Hydra checks the names of the fields (an unknown key is
an error there); it does not check their values, hence this module.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from parkour_torchrl.errors import ConfigError

__all__ = [
    "PPO_TEACHER_SCHEMA",
    "STUDENT_SCHEMA",
    "Rule",
    "boolean",
    "check_positive",
    "check_ppo_teacher_config",
    "check_student_config",
    "check_camera_fits_depth_pipeline",
    "config_for_resume",
    "finite_number",
    "non_negative_int",
    "non_negative_number",
    "one_of",
    "optional",
    "positive_int",
    "positive_number",
    "require",
    "resolve_device",
    "run_dir_of_checkpoint",
    "text",
    "unit_interval",
    "validate_config",
]

Rule = Callable[[Any], "str | None"]
_MISSING = object()


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def positive_int(value: Any) -> str | None:
    """An integer >= 1."""
    return None if _is_int(value) and value >= 1 else "an integer >= 1"


def non_negative_int(value: Any) -> str | None:
    """An integer >= 0."""
    return None if _is_int(value) and value >= 0 else "an integer >= 0"


def positive_number(value: Any) -> str | None:
    """A finite number > 0."""
    return None if _is_number(value) and value > 0 else "a finite number > 0"


def finite_number(value: Any) -> str | None:
    """A finite number (not a bool)."""
    return None if _is_number(value) else "a finite number"


def non_negative_number(value: Any) -> str | None:
    """A finite number >= 0."""
    return None if _is_number(value) and value >= 0 else "a finite number >= 0"


def unit_interval(value: Any) -> str | None:
    """A number in (0, 1] (discount factors, GAE's lambda)."""
    return None if _is_number(value) and 0 < value <= 1 else "a number in (0, 1]"


def open_unit_interval(value: Any) -> str | None:
    """A number in (0, 1) (PPO's clip range)."""
    return None if _is_number(value) and 0 < value < 1 else "a number in (0, 1)"


def boolean(value: Any) -> str | None:
    """``true`` or ``false`` (not 0/1, not a string)."""
    return None if isinstance(value, bool) else "true or false"


def text(value: Any) -> str | None:
    """A non-empty string."""
    return None if isinstance(value, str) and value else "a non-empty string"


def one_of(*choices: Any) -> Rule:
    """A rule accepting exactly ``choices``.

    Examples:
        >>> one_of("csv", "wandb")("mlflow")
        "one of ('csv', 'wandb')"
    """

    def rule(value: Any) -> str | None:
        return None if value in choices else f"one of {choices}"

    return rule


def optional(rule: Rule) -> Rule:
    """``rule`` or ``null``.

    Examples:
        >>> optional(positive_int)(None) is None, optional(positive_int)(0)
        (True, 'an integer >= 1 or null')
    """

    def allow_none(value: Any) -> str | None:
        if value is None:
            return None
        allowed = rule(value)
        return None if allowed is None else f"{allowed} or null"

    return allow_none


def require(name: str, value: Any, rule: Rule) -> Any:
    """``value`` if ``rule`` accepts it, else a :class:`ConfigError` naming ``name``, what is allowed and the value.

    The one check of a single setting (the env's arguments, a term's weight): the same
    rules and the same message as :func:`validate_config`.

    Examples:
        >>> require("num_envs", 4, positive_int)
        4
        >>> require("max_roll", True, positive_number)
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: max_roll must be a finite number > 0, got True
    """
    allowed = rule(value)
    if allowed is not None:
        raise ConfigError(f"{name} must be {allowed}, got {value!r}")
    return value


def _lookup(cfg: Mapping[str, Any], dotted: str) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return _MISSING
        node = node[part]
    return node


def validate_config(cfg: Mapping[str, Any], schema: Mapping[str, Rule]) -> None:
    """Raises :class:`ConfigError` naming the first field of ``cfg`` that breaks its rule.

    Absent fields are skipped: they belong to a config group that does not use them
    (``model.top_k`` for an MLP actor).

    Args:
        cfg: a (nested) mapping, e.g. a Hydra ``DictConfig``.
        schema: dotted field name -> rule.

    Examples:
        >>> validate_config({"algo": {"gamma": 0.99}}, {"algo.gamma": unit_interval, "model.top_k": positive_int})
        >>> validate_config({"algo": {"gamma": 2.0}}, {"algo.gamma": unit_interval})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: algo.gamma must be a number in (0, 1], got 2.0
    """
    for field, rule in schema.items():
        value = _lookup(cfg, field)
        if value is _MISSING:
            continue
        require(field, value, rule)


def check_positive(cfg: Mapping[str, Any], fields: Iterable[str], *, integer: bool = True) -> None:
    """:func:`validate_config` with one rule, positive integers (or numbers), for every field in ``fields``.

    Examples:
        >>> check_positive({"env": {"num_envs": 0}}, ["env.num_envs"])
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: env.num_envs must be an integer >= 1, got 0
    """
    validate_config(cfg, {field: positive_int if integer else positive_number for field in fields})


def resolve_device(value: Any, *, name: str = "device") -> torch.device:
    """The :class:`torch.device` for a ``device`` setting, checked against this machine.

    Raises:
        ConfigError: naming ``name``, the value and what this machine allows, for a
            string torch does not parse, a device type other than cpu/cuda, or a CUDA
            device this machine does not have.

    Examples:
        >>> resolve_device("cpu")
        device(type='cpu')
        >>> resolve_device("gpu")
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: device must be 'cpu', 'cuda' or 'cuda:<index>', got 'gpu'
    """
    allowed = "'cpu', 'cuda' or 'cuda:<index>'"
    try:
        device = torch.device(value)
    except (RuntimeError, TypeError, ValueError):
        raise ConfigError(f"{name} must be {allowed}, got {value!r}") from None
    if device.type == "cpu":
        return device
    if device.type != "cuda":
        raise ConfigError(f"{name} must be {allowed}, got {value!r}")
    if not torch.cuda.is_available():
        raise ConfigError(
            f"{name}={value!r} but CUDA is not available on this machine (torch {torch.__version__}); use {name}=cpu"
        )
    count = torch.cuda.device_count()
    if device.index is not None and device.index >= count:
        raise ConfigError(f"{name}={value!r} but this machine has {count} CUDA device(s): cuda:0 ... cuda:{count - 1}")
    return device


# The PPO teacher recipe's settings (conf/ppo_teacher.yaml and its groups). The env
# group's fields beyond num_envs are checked by ParkourEnv itself, which raises
# ConfigError naming them before any simulation is built.
PPO_TEACHER_SCHEMA: dict[str, Rule] = {
    "seed": non_negative_int,
    "device": text,
    "exp_name": text,
    "resume": optional(text),
    "noise": boolean,
    "torch_threads": optional(positive_int),
    "update_threads": optional(positive_int),
    "env.num_envs": positive_int,
    "algo.max_iterations": positive_int,
    "algo.max_minutes": optional(positive_number),
    "algo.steps_per_env": positive_int,
    "algo.epochs": positive_int,
    "algo.num_minibatches": positive_int,
    "algo.lr": positive_number,
    "algo.final_lr": optional(non_negative_number),
    "algo.adaptive_kl": boolean,
    "algo.target_kl": positive_number,
    "algo.min_lr": positive_number,
    "algo.max_lr": positive_number,
    "algo.gamma": unit_interval,
    "algo.lmbda": unit_interval,
    "algo.clip_epsilon": open_unit_interval,
    "algo.entropy_coeff": non_negative_number,
    "algo.critic_coeff": positive_number,
    "algo.max_grad_norm": positive_number,
    "algo.init_action_std": positive_number,
    "algo.roa_max_coeff": non_negative_number,
    "algo.roa_start": non_negative_int,
    "algo.roa_ramp": non_negative_int,
    "algo.history_update_every": positive_int,
    "algo.action_delay_from_iteration": optional(non_negative_int),
    "algo.history_lr": positive_number,
    "algo.velocity_lr": positive_number,
    "checkpoint.every": positive_int,
    "logger.kind": one_of("csv", "wandb", "tensorboard"),
    "logger.mode": one_of("offline", "online", "disabled"),
    "logger.project": optional(text),
    "model.name": text,
    "model.num_experts": positive_int,
    "model.top_k": positive_int,
    "model.importance_weight": non_negative_number,
    "model.load_weight": non_negative_number,
    "model.noisy_gating": boolean,
}


def check_ppo_teacher_config(cfg: Mapping[str, Any]) -> None:
    """Every check of the PPO teacher's settings that needs no env: the schema, then the cross-field ones.

    Raises:
        ConfigError: naming the first bad field.

    Examples:
        >>> cfg = {"env": {"num_envs": 4}, "algo": {"steps_per_env": 2, "num_minibatches": 3}}
        >>> check_ppo_teacher_config(cfg)
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: algo.num_minibatches must divide env.num_envs * algo.steps_per_env = 8, got 3
    """
    validate_config(cfg, PPO_TEACHER_SCHEMA)
    num_envs, steps, minibatches = (_lookup(cfg, f) for f in ("env.num_envs", "algo.steps_per_env", "algo.num_minibatches"))
    if _MISSING not in (num_envs, steps, minibatches) and (num_envs * steps) % minibatches:
        raise ConfigError(
            f"algo.num_minibatches must divide env.num_envs * algo.steps_per_env = {num_envs * steps}, got {minibatches}"
        )
    min_lr, max_lr = _lookup(cfg, "algo.min_lr"), _lookup(cfg, "algo.max_lr")
    if _MISSING not in (min_lr, max_lr) and min_lr > max_lr:
        raise ConfigError(f"algo.min_lr must be <= algo.max_lr = {max_lr}, got {min_lr}")
    final_lr, adaptive = _lookup(cfg, "algo.final_lr"), _lookup(cfg, "algo.adaptive_kl")
    if final_lr not in (_MISSING, None) and adaptive is True:
        raise ConfigError(f"algo.final_lr anneals a fixed lr: it needs algo.adaptive_kl=false, got final_lr {final_lr}"
                          " with adaptive_kl true")
    experts, top_k = _lookup(cfg, "model.num_experts"), _lookup(cfg, "model.top_k")
    if _MISSING not in (experts, top_k) and top_k > experts:
        raise ConfigError(f"model.top_k must be <= model.num_experts = {experts}, got {top_k}")


# The depth student recipe's settings (conf/student.yaml). The model is the teacher
# checkpoint's; the env group's fields are checked by ParkourEnv, as for the teacher.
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
    "student.hidden_size": positive_int,
    "student.yaw_threshold": positive_number,
    "algo.max_iterations": positive_int,
    "algo.max_minutes": optional(positive_number),
    "algo.steps_per_env": positive_int,
    "algo.teacher_act_iterations": non_negative_int,
    "algo.lr": positive_number,
    "algo.max_grad_norm": optional(positive_number),
    "algo.action_coeff": non_negative_number,
    "algo.yaw_coeff": non_negative_number,
    "algo.aux_coeff": non_negative_number,
    "algo.loss_function": one_of("l2", "l1", "smooth_l1"),
    "checkpoint.every": positive_int,
    "logger.kind": one_of("csv", "wandb", "tensorboard"),
    "logger.mode": one_of("offline", "online", "disabled"),
    "logger.project": optional(text),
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
    validate_config(cfg, STUDENT_SCHEMA)
    camera = _lookup(cfg, "env.depth_camera")
    if camera is not _MISSING and camera in (None, False):
        raise ConfigError(f"env.depth_camera must be true or a camera config (the student sees depth), got {camera!r}")
    if isinstance(camera, Mapping):
        check_camera_fits_depth_pipeline(camera)


def check_camera_fits_depth_pipeline(camera: Mapping[str, Any], name: str = "env.depth_camera") -> None:
    """Refuses a camera image smaller than the depth pipeline needs: its crop, then a resize that only downsamples.

    Raises:
        ConfigError: naming the camera's size and the least one that fits.

    Examples:
        >>> check_camera_fits_depth_pipeline({"height": 60, "width": 80})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: env.depth_camera {height: 60, width: 80} is too small for the depth pipeline: it crops 16 rows and 25 columns, then downsamples to 58 x 87, so it needs height >= 74 and width >= 112
    """
    from parkour_torchrl.sensors.depth_camera import DepthCameraConfig
    from parkour_torchrl.transforms.depth import DepthPipelineConfig

    depth = DepthPipelineConfig()
    left, right, top, bottom = depth.crop
    need_h, need_w = top + bottom + depth.out_height, left + right + depth.out_width
    height, width = camera.get("height", DepthCameraConfig.height), camera.get("width", DepthCameraConfig.width)
    if not (isinstance(height, int) and isinstance(width, int)):
        return  # the camera's own check names a non-integer size
    if height < need_h or width < need_w:
        raise ConfigError(f"{name} {{height: {height}, width: {width}}} is too small for the depth pipeline: it crops "
                          f"{top + bottom} rows and {left + right} columns, then downsamples to {depth.out_height} x "
                          f"{depth.out_width}, so it needs height >= {need_h} and width >= {need_w}")


def run_dir_of_checkpoint(checkpoint: str | Path | None) -> Path | None:
    """The run folder of a recipe checkpoint (``<run>/checkpoints/<name>.pt``), or ``None`` elsewhere.

    Examples:
        >>> str(run_dir_of_checkpoint("outputs/ppo_teacher/moe/2026-12-15_08-00-00/checkpoints/last.pt"))
        'outputs/ppo_teacher/moe/2026-12-15_08-00-00'
        >>> run_dir_of_checkpoint("teacher.pt") is None
        True
    """
    if not checkpoint:
        return None
    path = Path(checkpoint)
    return path.parent.parent if path.parent.name == "checkpoints" else None


def _override_key(override: str) -> str | None:
    """The config path an override string sets or deletes (``+a.b=1`` -> ``a.b``); None for hydra's own."""
    key = override.split("=", 1)[0].lstrip("+~").strip()
    if not key or key == "hydra" or key.startswith("hydra."):
        return None
    return key.split("@", 1)[0]  # a package-qualified group override (`model@x=y`) sets its group


def config_for_resume(
    composed: Any, checkpoint_config: Mapping[str, Any], overrides: Sequence[str], groups: Sequence[str] = ()
) -> Any:
    """The configuration a resumed run uses: the checkpoint's, with the command line's overrides on top.

    Hydra composes ``composed`` from the recipe's defaults and the command line; a
    resumed run must instead continue with what the checkpoint was trained with,
    changing only what the user asked for again. So the result is ``composed`` (its
    defaults fill fields a newer version added) merged with the checkpoint's config,
    whose config groups (``groups``: ``model``, ``env``, ...) replace composed's
    whole, since another choice of a group has other fields; and then, for each key that ``overrides`` names (``algo.max_iterations=300``, a
    group such as ``env=paper``, ``+new.key=1``; ``~key`` deletes), ``composed``'s
    value again. Whether a changed model still fits the checkpoint is checked when
    the weights are loaded.

    Args:
        composed: Hydra's composed ``DictConfig``.
        checkpoint_config: the ``"config"`` entry of the checkpoint (a plain dict).
        overrides: the command line's overrides (``HydraConfig.get().overrides.task``).
        groups: the top-level keys that are config groups
            (``HydraConfig.get().runtime.choices``).

    Returns:
        A new ``DictConfig``.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> composed = OmegaConf.create({"seed": 0, "algo": {"lr": 2e-4, "max_iterations": 300}, "resume": "x.pt"})
        >>> saved = {"seed": 3, "algo": {"lr": 1e-3, "max_iterations": 100}, "resume": None}
        >>> cfg = config_for_resume(composed, saved, ["resume=x.pt", "algo.max_iterations=300"])
        >>> cfg.seed, cfg.algo.lr, cfg.algo.max_iterations, cfg.resume
        (3, 0.001, 300, 'x.pt')
    """
    from omegaconf import OmegaConf, open_dict

    base = OmegaConf.create(OmegaConf.to_container(composed, resolve=False))
    OmegaConf.set_struct(base, False)
    saved = dict(checkpoint_config)
    for group in groups:
        if group in saved and group in base:
            del base[group]
    merged = OmegaConf.merge(base, OmegaConf.create(saved))
    for override in [*overrides, "resume"]:
        key = _override_key(override)
        if key is None:
            continue
        if override.lstrip().startswith("~"):
            parent, _, leaf = key.rpartition(".")
            node = OmegaConf.select(merged, parent) if parent else merged
            if node is not None and leaf in node:
                with open_dict(node):
                    del node[leaf]
            continue
        OmegaConf.update(merged, key, OmegaConf.select(composed, key), merge=False, force_add=True)
    return merged
