"""Configuration checks that run before anything expensive is built, and resume's config merge.

A setting is checked against a *rule*: a small callable that returns ``None`` for a good
value and otherwise a phrase saying what is allowed; :func:`require` turns a refusal into
a :class:`~parkour_torchrl.errors.ConfigError` naming the field, the allowed values and
the value. A config section is a frozen dataclass (:class:`Section`, and
:class:`~parkour_torchrl.envs.ParkourEnvConfig`) whose fields carry their rule
(:func:`rule`), default and description (its docstring's ``Args:``): checked when it is
made, stored in Hydra's ``ConfigStore`` as the recipes' defaults
(:mod:`parkour_torchrl.configs`), and read by their ``--help``.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import torch

from parkour_torchrl.errors import ConfigError

__all__ = [
    "MISSING",
    "Rule",
    "Section",
    "boolean",
    "check_camera_fits_depth_pipeline",
    "check_fields",
    "config_for_resume",
    "field_defaults",
    "field_docs",
    "field_rules",
    "finite_number",
    "lookup",
    "non_negative_int",
    "non_negative_number",
    "one_of",
    "optional",
    "plain",
    "positive_int",
    "positive_number",
    "require",
    "resolve_device",
    "rule",
    "run_dir_of_checkpoint",
    "text",
    "unit_interval",
]

Rule = Callable[[Any], "str | None"]
#: what :func:`lookup` returns for a field a config does not have
MISSING = object()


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

    The one check of a setting: a config dataclass's fields (:func:`check_fields`), the
    env's arguments, a term's weight.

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


def lookup(cfg: Mapping[str, Any], dotted: str) -> Any:
    """The value at ``dotted`` (``algo.lr``) of a nested mapping, or :data:`MISSING`."""
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return MISSING
        node = node[part]
    return node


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


# --- settings as dataclass fields ---------------------------------------------------------


def rule(check: Rule) -> dict[str, Rule]:
    """The metadata of a dataclass field checked by ``check``: ``field(default=1, metadata=rule(positive_int))``.

    The field's rule is then its one check (:func:`check_fields`) and the allowed values
    its ``--help`` names (:func:`field_rules`).
    """
    return {"rule": check}


def field_rules(cls: type) -> dict[str, Rule]:
    """Field name -> rule, for the fields of dataclass ``cls`` that have one (:func:`rule`).
    """
    return {f.name: f.metadata["rule"] for f in dataclasses.fields(cls) if "rule" in f.metadata}


def check_fields(instance: Any, prefix: str = "") -> None:
    """Checks every field of dataclass ``instance`` against its rule; the error names ``prefix + name``."""
    for name, check in field_rules(type(instance)).items():
        require(prefix + name, getattr(instance, name), check)


def plain(value: Any) -> Any:
    """``value`` as YAML holds it: tuples as lists, dataclasses as dicts of their init fields.

    Examples:
        >>> plain({"range": (0.0, 0.9)})
        {'range': [0.0, 0.9]}
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value) if f.init}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    return value


def field_defaults(cls: type) -> dict[str, Any]:
    """The defaults of the init fields of dataclass ``cls`` as YAML holds them (tuples as lists).

    This is what a recipe's config group is built on (:mod:`parkour_torchrl.configs` stores
    it in Hydra's ``ConfigStore``), so that its YAML lists only what differs.
    """
    out = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.default is not dataclasses.MISSING:
            out[f.name] = plain(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = plain(f.default_factory())
    return out


_ARG = re.compile(r"^(\s+)([A-Za-z_][\w]*(?:,\s*[A-Za-z_][\w]*)*):\s*(.*)$")
_ROLE = re.compile(r":[\w:]+:`~?([^`<]+?)(?:\s*<[^>]*>)?`")


def _unmark(text: str) -> str:
    # reST to plain words: :class:`~a.b.C` -> C, ``x`` -> x
    return _ROLE.sub(lambda m: m[1].rsplit(".", 1)[-1], text).replace("``", "")


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its description in the ``Args:`` (or ``Attributes:``) of ``cls``'s docstring, as plain text.

    The one place a setting is described: the class's documentation and the recipes'
    ``--help`` (:func:`~parkour_torchrl.utils.hydra_app.recipe_help`) read it. An entry
    may describe several fields (``max_roll, max_pitch: ...``). A subclass's docstring
    describes the fields it adds or words anew; the others keep its bases' descriptions.
    """
    described: dict[str, str] = {}
    for klass in reversed(cls.__mro__):  # the base first: a subclass's words win
        if "__doc__" in vars(klass) and klass.__doc__:
            described.update(_own_field_docs(klass.__doc__))
    return described


def _own_field_docs(doc: str) -> dict[str, str]:
    docs: dict[str, list[str]] = {}
    names: list[str] = []
    indent = None
    in_args = False
    for line in inspect.cleandoc(doc).splitlines():
        if line.strip() in ("Args:", "Attributes:") and not docs:  # a dataclass's fields are either
            in_args = True
            continue
        if not in_args:
            continue
        if line.strip() and not line.startswith((" ", "\t")):
            break  # the next section (Attributes:, Examples:)
        match = _ARG.match(line)
        if match and (indent is None or len(match[1]) == indent):
            indent = len(match[1])
            names = [name.strip() for name in match[2].split(",")]
            for name in names:
                docs[name] = [match[3].strip()]
        elif names and line.strip():
            for name in names:
                docs[name].append(line.strip())
    return {name: _unmark(" ".join(words)).strip() for name, words in docs.items()}


SectionT = TypeVar("SectionT", bound="Section")


@dataclasses.dataclass(frozen=True)
class Section:
    """Base of a recipe config section (``algo``, ``student``, ...): a frozen dataclass checked when made.

    A subclass sets :attr:`key` (the section's key in the recipe's config; ``""`` for
    the recipe's top-level fields), gives each
    field a default, a rule (:func:`rule`) and a line in its docstring's ``Args:``; the
    defaults are the section's config in Hydra's ``ConfigStore``
    (:mod:`parkour_torchrl.configs`), so its YAML lists only what differs, and the
    rules and descriptions are its ``--help``. A bad value fails with the one line
    :func:`require` writes, naming ``<key>.<field>``.

    Examples:
        >>> import dataclasses
        >>> @dataclasses.dataclass(frozen=True)
        ... class Checkpointing(Section):
        ...     __doc__ = "Checkpoints.\\n\\n    Args:\\n        every: a checkpoint every this many ``iterations``."
        ...     key = "checkpoint"
        ...     every: int = dataclasses.field(default=50, metadata=rule(positive_int))
        >>> field_defaults(Checkpointing), field_docs(Checkpointing), field_rules(Checkpointing)["every"](0)
        ({'every': 50}, {'every': 'a checkpoint every this many iterations.'}, 'an integer >= 1')
        >>> Checkpointing.from_config({"every": 0})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: checkpoint.every must be an integer >= 1, got 0
        >>> Checkpointing.from_config({"evrey": 5})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: checkpoint has no setting 'evrey'; expected some of ['every']
    """

    #: the section's key in the recipe's config: errors name ``<key>.<field>`` (``""``: the top level, ``<field>``)
    key: ClassVar[str] = ""

    def __post_init__(self) -> None:
        check_fields(self, f"{self.key}." if self.key else "")

    @classmethod
    def from_config(cls: type[SectionT], values: Mapping[str, Any]) -> SectionT:
        """The section built from a (composed) mapping: absent fields keep their defaults, unknown ones fail.
        """
        if hasattr(values, "_metadata"):  # an OmegaConf node: its plain values, interpolations resolved
            from omegaconf import OmegaConf

            values = OmegaConf.to_container(values, resolve=True)
        known = {f.name for f in dataclasses.fields(cls) if f.init}
        if not isinstance(values, Mapping):
            raise ConfigError(f"{cls.key} must be a mapping of {sorted(known)}, got {values!r}")
        for key in values:
            if key not in known:
                raise ConfigError(f"{cls.key or 'the config'} has no setting {key!r}; expected some of {sorted(known)}")
        missing = sorted(name for name in known - set(values) if _required(cls, name))
        if missing:
            prefix = f"{cls.key}." if cls.key else ""
            raise ConfigError(f"{prefix}{missing[0]} must be set: {field_docs(cls).get(missing[0], 'it has no default')}")
        return cls(**values)

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """The fields' defaults as YAML holds them: the section's node in Hydra's ``ConfigStore``."""
        return field_defaults(cls)


def _required(cls: type, name: str) -> bool:
    # a field without a default (the model group's ``name``): its YAML option sets it
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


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
