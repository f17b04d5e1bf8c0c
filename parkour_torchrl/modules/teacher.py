"""The phase-1 (privileged) teacher: its policy, critic and auxiliary networks, and the model that groups them.

:func:`make_teacher_policy` puts the scandots and physics encoders before the actor (they
train jointly with it, as in EP) and a Gaussian head after it; :func:`make_teacher_critic`
reads the noise-free observations. :class:`TeacherModel` groups every network of phase 1
(policy, critic, the history encoder trained by ROA and the velocity estimator) together
with the configuration that rebuilds them, so that a checkpoint can recreate the exact
networks (:meth:`TeacherModel.from_config`). The keys these networks read and write and
the env transforms that make the teacher's observations are
:mod:`parkour_torchrl.modules.teacher_inputs`, re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict.nn import (
    AddStateIndependentNormalScale,
    InteractionType,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictSequential,
)
from torch import nn
from torchrl.modules import IndependentNormal, ValueOperator

from parkour_torchrl import layout
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules.actors import ACTOR_NAMES, make_actor
from parkour_torchrl.modules.auxiliary import NetworkActor
from parkour_torchrl.modules.encoders import (
    HistoryEncoder,
    PhysicsEncoder,
    ScandotsEncoder,
    VelocityEstimator,
    make_critic_net,
)
from parkour_torchrl.modules import teacher_inputs
from parkour_torchrl.modules.teacher_inputs import (
    ACTOR_INPUT_KEY,
    ACTOR_PROPRIO_KEY,
    CRITIC_INPUT_DIM,
    CRITIC_INPUT_KEY,
    CRITIC_OBS_LAYOUT,
    HISTORY_LATENT_KEY,
    PERCEPTION_LATENT_KEY,
    PHASE1_ACTOR_INPUT_KEYS,
    PHYS_LATENT_KEY,
    PROPRIO_FRAMES_KEY,
    PROPRIO_HISTORY_KEY,
    SCANDOT_UNDER_BASE,
    TRAINED_INPUT_COLUMNS,
    VELOCITY_ESTIMATE_KEY,
    Concat,
    example_teacher_observation,
    flat_scandots_policy,
    teacher_env_transforms,
)

__all__ = [
    "TeacherModel",
    "make_history_encoder",
    "make_teacher_critic",
    "make_teacher_model",
    "make_teacher_policy",
    "make_velocity_estimator",
    # the teacher's inputs, imported from here by recipes and users: teacher_inputs' own list
    *teacher_inputs.__all__,
]


def make_teacher_policy(
    actor: str | nn.Module = "moe",
    *,
    init_action_std: float = 1.0,
    **actor_kwargs: Any,
) -> ProbabilisticTensorDictSequential:
    """The phase-1 stochastic policy: encoders, 591-input actor and a Gaussian head.

    Reads the env's ``scandots``, ``priv_phys``, ``priv_robot``, ``heading`` and the
    transforms' :data:`ACTOR_PROPRIO_KEY` / :data:`PROPRIO_HISTORY_KEY`; writes
    ``perception_latent``, ``phys_latent``, ``actor_input``, ``loc``, ``scale``,
    ``action`` and its log-probability (plus the actor's own entries: the MoE's
    ``("moe", ...)``, a network's ``("aux_loss", name)``).
    The action std is a learned, state-independent parameter starting at
    ``init_action_std`` (EP: 1.0).

    Args:
        actor: one of :data:`parkour_torchrl.modules.ACTOR_NAMES`, or a network
            mapping the actor input ``(..., 591)`` to the action mean ``(..., 12)``,
            used as it is (not copied) inside a
            :class:`~parkour_torchrl.modules.auxiliary.NetworkActor`; such a network
            may declare auxiliary losses (``aux_loss_names``, see that class).
        init_action_std: initial standard deviation of the action distribution.
        **actor_kwargs: for a zoo name, forwarded to
            :func:`parkour_torchrl.modules.make_actor` (MoE fields: num_experts, top_k,
            importance_weight, ...); none for a network.

    Returns:
        A :class:`~tensordict.nn.ProbabilisticTensorDictSequential`.

    Examples:
        >>> from tensordict import TensorDict
        >>> policy = make_teacher_policy("mlp_small")
        >>> td = policy(example_teacher_observation(batch_size=4))
        >>> td["action"].shape
        torch.Size([4, 12])
    """
    if not init_action_std > 0:
        raise ConfigError(f"init_action_std must be > 0, got {init_action_std}")
    scandots_encoder = TensorDictModule(
        ScandotsEncoder(), in_keys=[layout.SCANDOTS_KEY], out_keys=[PERCEPTION_LATENT_KEY]
    )
    physics_encoder = TensorDictModule(
        PhysicsEncoder(), in_keys=[layout.PRIV_PHYS_KEY], out_keys=[PHYS_LATENT_KEY]
    )
    actor_input = TensorDictModule(
        Concat(), in_keys=list(PHASE1_ACTOR_INPUT_KEYS.values()), out_keys=[ACTOR_INPUT_KEY]
    )
    if isinstance(actor, str):
        actor_module = make_actor(actor, in_keys=(ACTOR_INPUT_KEY,), out_keys=("loc",),
                                  input_grad_columns=TRAINED_INPUT_COLUMNS, **actor_kwargs)
    elif isinstance(actor, nn.Module):
        if actor_kwargs:
            raise ConfigError(
                f"actor arguments {sorted(actor_kwargs)} apply to zoo names only; the network "
                f"{type(actor).__name__} is used as it is given"
            )
        actor_module = NetworkActor(actor, in_keys=(ACTOR_INPUT_KEY,), out_keys=("loc",))
    else:
        raise ConfigError(f"actor must be a zoo name ({', '.join(ACTOR_NAMES)}) or an nn.Module, got {actor!r}")
    scale = TensorDictModule(
        AddStateIndependentNormalScale(
            layout.ACTION_DIM, scale_mapping="exp", init_value=math.log(init_action_std)
        ),
        in_keys=["loc"],
        out_keys=["loc", "scale"],
    )
    head = ProbabilisticTensorDictModule(
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=IndependentNormal,
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )
    return ProbabilisticTensorDictSequential(
        scandots_encoder, physics_encoder, actor_input, actor_module, scale, head
    )


def make_teacher_critic(hidden: Sequence[int] | None = None) -> TensorDictSequential:
    """The critic: an MLP (512-256-128) on the noise-free observations.

    Reads :data:`CRITIC_OBS_LAYOUT` (``("critic", "proprio")``, heading, scandots,
    priv_phys, priv_robot: 220 features) and writes ``state_value``.

    Args:
        hidden: hidden sizes; ``None`` uses ``make_critic_net``'s default (512-256-128, EP's critic).

    Examples:
        >>> critic = make_teacher_critic()
        >>> critic(example_teacher_observation(batch_size=3))["state_value"].shape
        torch.Size([3, 1])
    """
    kwargs = {} if hidden is None else {"hidden": tuple(hidden)}
    return TensorDictSequential(
        TensorDictModule(Concat(), in_keys=[k for k, _ in CRITIC_OBS_LAYOUT], out_keys=[CRITIC_INPUT_KEY]),
        ValueOperator(make_critic_net(CRITIC_INPUT_DIM, **kwargs), in_keys=[CRITIC_INPUT_KEY]),
    )


def make_history_encoder() -> TensorDictModule:
    """The ROA history encoder: ``proprio_history`` (480) -> ``history_latent`` (20).

    Examples:
        >>> enc = make_history_encoder()
        >>> enc(example_teacher_observation(batch_size=2))["history_latent"].shape
        torch.Size([2, 20])
    """
    return TensorDictModule(HistoryEncoder(), in_keys=[PROPRIO_HISTORY_KEY], out_keys=[HISTORY_LATENT_KEY])


def make_velocity_estimator() -> TensorDictModule:
    """The velocity estimator: noisy proprio (48) -> ``velocity_estimate`` (3, scaled like ``priv_robot[:3]``).

    Phase 1 trains it (MSE to the true velocity) without using it; phase 2 pads its
    estimate to the 9-wide robot latent.

    Examples:
        >>> est = make_velocity_estimator()
        >>> est(example_teacher_observation(batch_size=2))["velocity_estimate"].shape
        torch.Size([2, 3])
    """
    return TensorDictModule(VelocityEstimator(), in_keys=[ACTOR_PROPRIO_KEY], out_keys=[VELOCITY_ESTIMATE_KEY])


class TeacherModel(nn.Module):
    """Every network of phase 1, with the configuration that rebuilds it.

    The actor is a name of the zoo of paper Table I (:data:`parkour_torchrl.modules.ACTOR_NAMES`)
    or any network mapping the 591-wide actor input to the 12 action means
    (``TeacherModel(MyNet())``, ``examples/custom_actor.py``). A network may declare
    auxiliary losses (``aux_loss_names``, returned after the action mean: see
    :class:`~parkour_torchrl.modules.auxiliary.NetworkActor`); the PPO and DAgger losses
    add them to their totals.

    Saving and reloading: :attr:`config` holds everything needed to rebuild a zoo model
    (``actor_name``, ``actor_kwargs``, ``init_action_std``). A network's constructor and
    its arguments are the user's, so for a network the config records its ``actor_name``
    (``name``, by default the class name) and its class (``actor_module``), and rebuilding
    takes the network again: ``TeacherModel.from_checkpoint(path, actor=MyNet())`` (or
    :meth:`from_config` likewise) builds the model around a fresh ``MyNet()`` and loads
    every weight, the network's included, from the checkpoint. Without ``actor``, or with
    a network of another class, it raises a :class:`~parkour_torchrl.errors.ConfigError`
    naming the class the checkpoint needs; weights that do not fit raise a
    :class:`~parkour_torchrl.errors.CheckpointError`. A network built from an import spec
    (:meth:`from_actor_spec`, the recipes' ``model=custom model.network=<spec>``) records
    the spec and its arguments, and rebuilds itself from them without ``actor``.

    Attributes:
        policy: the stochastic policy (:func:`make_teacher_policy`).
        critic: the value network (:func:`make_teacher_critic`).
        history_encoder: the ROA history encoder (:func:`make_history_encoder`).
        velocity_estimator: the velocity estimator (:func:`make_velocity_estimator`).
        physics_encoder: the policy's privileged-physics encoder (shared with ``policy``).
        config: the plain-dict configuration accepted by :meth:`from_config`.

    Args:
        actor: a zoo name, or a network (used as it is, not copied).
        init_action_std: initial action standard deviation.
        name: for a network, the name recorded in :attr:`config` and shown by
            :attr:`name` (default: its class name); a zoo actor's name is its own.
        **actor_kwargs: for a zoo name, forwarded to ``make_actor`` (MoE fields).

    Examples:
        >>> model = TeacherModel("mlp_small")
        >>> clone = TeacherModel.from_config(model.config)
        >>> clone.load_state_dict(model.state_dict())
        <All keys matched successfully>
        >>> import torch
        >>> net = torch.nn.Sequential(torch.nn.Linear(591, 64), torch.nn.ELU(), torch.nn.Linear(64, 12))
        >>> custom = TeacherModel(net, name="tiny")
        >>> custom.name, custom.config["actor_module"]
        ('tiny', 'Sequential')
        >>> again = TeacherModel.from_config(custom.config, actor=torch.nn.Sequential(
        ...     torch.nn.Linear(591, 64), torch.nn.ELU(), torch.nn.Linear(64, 12)))
        >>> again.load_state_dict(custom.state_dict())
        <All keys matched successfully>
    """

    def __init__(
        self,
        actor: str | nn.Module = "moe",
        *,
        init_action_std: float = 1.0,
        name: str | None = None,
        **actor_kwargs: Any,
    ) -> None:
        super().__init__()
        if isinstance(actor, str):
            if name is not None and name != actor:
                raise ConfigError(f"name={name!r} is for a network actor; the zoo actor {actor!r} is named by itself")
            actor_name = actor
        elif isinstance(actor, nn.Module):
            actor_name = type(actor).__qualname__ if name is None else name
            if not isinstance(actor_name, str) or not actor_name:
                raise ConfigError(f"name must be a non-empty str, got {name!r}")
        else:
            raise ConfigError(f"actor must be a zoo name or an nn.Module, got {actor!r}")
        self.policy = make_teacher_policy(actor, init_action_std=init_action_std, **actor_kwargs)
        self.critic = make_teacher_critic()
        self.history_encoder = make_history_encoder()
        self.velocity_estimator = make_velocity_estimator()
        self.config: dict[str, Any] = {
            "actor_name": actor_name,
            "init_action_std": init_action_std,
            "actor_kwargs": dict(actor_kwargs),
        }
        if not isinstance(actor, str):
            self.config["actor_module"] = type(actor).__qualname__

    @property
    def physics_encoder(self) -> TensorDictModule:
        return self.policy[1]

    @property
    def actor(self) -> nn.Module:
        """The actor TensorDict module (the MoE / MLP / network reading ``actor_input``)."""
        return self.policy[3]

    @property
    def name(self) -> str:
        return self.config["actor_name"]

    @classmethod
    def from_actor_spec(
        cls, spec: str, kwargs: Mapping[str, Any] | None = None, *, init_action_std: float = 1.0,
        name: str | None = None,
    ) -> TeacherModel:
        """A model around ``import_object(spec)(**kwargs)``, the spec recorded so that it rebuilds itself.

        Args:
            spec: ``"<module or file.py>:<class or factory>"``
                (:func:`~parkour_torchrl.utils.imports.import_object`), which builds a
                network from the 591-wide actor input to the 12 action means.
            kwargs: its keyword arguments (plain values: they are saved in :attr:`config`).
            init_action_std: initial action standard deviation.
            name: the model's name (default: the network's class name).

        Raises:
            ConfigError: the spec does not import, or does not build an ``nn.Module``.

        Examples:
            >>> model = TeacherModel.from_actor_spec("torch.nn:Linear", {"in_features": 591, "out_features": 12})
            >>> model.name, model.config["actor_spec"]["object"]
            ('Linear', 'torch.nn:Linear')
            >>> clone = TeacherModel.from_config(model.config)  # no actor=: rebuilt from the spec
            >>> clone.load_state_dict(model.state_dict())
            <All keys matched successfully>
        """
        from parkour_torchrl.utils.imports import import_object

        kwargs = dict(kwargs or {})
        factory = import_object(spec, setting="model.network")
        try:
            net = factory(**kwargs)
        except TypeError as error:
            raise ConfigError(f"model.network {spec!r} cannot be built with {kwargs}: {error}") from None
        if not isinstance(net, nn.Module):
            raise ConfigError(f"model.network {spec!r} must build an nn.Module, got {type(net).__name__}")
        model = cls(net, init_action_std=init_action_std, name=name)
        model.config["actor_spec"] = {"object": spec, "kwargs": kwargs}
        return model

    @classmethod
    def from_config(cls, config: Mapping[str, Any], *, actor: nn.Module | None = None) -> TeacherModel:
        """Rebuilds the networks described by ``config`` (see :attr:`config`; the weights are new).

        Args:
            config: a :attr:`config`.
            actor: for a config of a network actor (one with ``actor_module``), a fresh
                network of that class; ``None`` for a zoo actor.

        Raises:
            ConfigError: ``actor`` is missing for a network actor, of another class, or
                given for a zoo actor.
        """
        missing = {"actor_name", "actor_kwargs"} - set(config)
        if missing:
            raise ValueError(f"teacher model config lacks {sorted(missing)}; got keys {sorted(config)}")
        init_action_std = config.get("init_action_std", 1.0)
        needed = config.get("actor_module")
        if needed is None:
            if actor is not None:
                raise ConfigError(
                    f"this model's actor is the zoo's {config['actor_name']!r}, rebuilt from its name; "
                    f"do not pass actor= ({type(actor).__name__})"
                )
            return cls(config["actor_name"], init_action_std=init_action_std, **dict(config["actor_kwargs"]))
        spec = config.get("actor_spec")
        if actor is None and spec is not None:
            return cls.from_actor_spec(spec["object"], spec.get("kwargs"), init_action_std=init_action_std,
                                       name=config["actor_name"])
        if actor is None:
            raise ConfigError(
                f"this model's actor is a {needed} network ({config['actor_name']!r}), which cannot be rebuilt "
                f"from a name: pass a fresh one, actor={needed}(...)"
            )
        if type(actor).__qualname__ != needed:
            raise ConfigError(f"this model's actor is a {needed} network, got actor={type(actor).__qualname__}")
        model = cls(actor, init_action_std=init_action_std, name=config["actor_name"])
        if spec is not None:
            model.config["actor_spec"] = dict(spec)
        return model

    @classmethod
    def from_checkpoint(
        cls, path, map_location: str | torch.device = "cpu", *, actor: nn.Module | None = None
    ) -> TeacherModel:
        """Rebuilds the networks recorded in a training checkpoint and loads their weights.

        Args:
            path: a checkpoint written by the teacher recipe (``checkpoints/last.pt``).
            map_location: where to put the weights.
            actor: for a model whose actor is a network, a fresh network of its class
                (its weights are loaded from the checkpoint); see :meth:`from_config`.

        Examples:
            >>> import tempfile, torch
            >>> from parkour_torchrl.utils import make_training_checkpoint, save_checkpoint
            >>> model = TeacherModel("mlp_small")
            >>> path = save_checkpoint(make_training_checkpoint(iteration=0, model=model, optimizers={}),
            ...                        tempfile.mkdtemp() + "/last.pt")
            >>> TeacherModel.from_checkpoint(path).config == model.config
            True
        """
        from parkour_torchrl.utils.checkpoint import load_checkpoint, load_model_state

        checkpoint = load_checkpoint(path)
        if "model_config" not in checkpoint:
            raise ConfigError(f"checkpoint {path} has no 'model_config' entry to rebuild the networks from")
        model = cls.from_config(checkpoint["model_config"], actor=actor)
        load_model_state(model, checkpoint, path=path)
        return model.to(map_location)

    def actor_critic_parameters(self) -> list[nn.Parameter]:
        """Parameters trained by the PPO loss (policy incl. encoders, and critic)."""
        return [*self.policy.parameters(), *self.critic.parameters()]


def make_teacher_model(model: Mapping[str, Any], *, init_action_std: float = 1.0) -> TeacherModel:
    """The teacher of a recipe's ``model`` group (``conf/model/*.yaml``).

    A zoo actor is its ``name`` and fields (``conf/model/moe.yaml``); ``name: custom``
    takes the user's network from ``network``, an import spec
    (``"<module or file.py>:<class>"``), built with ``network_kwargs``
    (``conf/model/custom.yaml``; :meth:`TeacherModel.from_actor_spec`).

    Raises:
        ConfigError: a custom model without a ``network``, or one that does not build.

    Examples:
        >>> make_teacher_model({"name": "mlp_small"}).name
        'mlp_small'
        >>> make_teacher_model({"name": "custom", "network": "torch.nn:Linear",
        ...                     "network_kwargs": {"in_features": 591, "out_features": 12}}).name
        'Linear'
        >>> make_teacher_model({"name": "custom", "network": None})
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: model.network must be '<module or file.py>:<name>', got None
    """
    fields = {k: v for k, v in dict(model).items() if k != "name"}
    if model.get("name") == "custom":
        return TeacherModel.from_actor_spec(fields.get("network"), fields.get("network_kwargs"),
                                            init_action_std=init_action_std)
    return TeacherModel(model["name"], init_action_std=init_action_std, **fields)
