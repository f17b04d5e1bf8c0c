"""The phase-2 (deployable) depth student, distilled from a teacher by DAgger.

The student is a copy of the teacher's actor (MoE or MLP, its weights) reading the
same 591-wide input (:data:`parkour_torchrl.layout.ACTOR_INPUT_LAYOUT`), with every
privileged part replaced by an estimate from the robot's own sensors::

    actor_proprio (48, noisy) | heading (2: estimated yaw where |delta_yaw| < 0.6, else oracle)
    | depth_latent (32, DepthEncoder: CNN + GRU) | phys_latent (20, the teacher's ROA history encoder)
    | robot_latent (9, the teacher's velocity estimator, zero padded) | proprio_history (480, noisy)

As in Extreme Parkour (EP, ``rsl_rl/runners/on_policy_runner.py``, ``learn_vision``):
the depth encoder's yaw head estimates the heading, which replaces the oracle
heading in the actor input only for the envs whose ``delta_yaw_ok`` holds (EP,
``legged_gym/envs/base/legged_robot.py``, ``step``), and it enters the actor input
detached (``yaw.detach()``), so that the heading is trained by the yaw loss alone.
The student acts with the actor's mean (EP's ``depth_actor`` has no sampling).

The GRU's state travels in the tensordict (TorchRL's
:class:`~torchrl.modules.GRUModule`): add :class:`~torchrl.envs.InitTracker` and
:meth:`StudentModel.make_tensordict_primer` to the env (:func:`student_env_transforms`
does both, with the train-mode depth pipeline), and run a loss over ``(envs, time)``
segments under :func:`torchrl.modules.set_recurrent_mode` (the DAgger loss does).

As EP, which steps its depth encoder only on the policy steps that bring a new frame
(every 5th, ``if infos["depth"] != None``), the CNN encodes each capture once: the
env transforms flag the steps whose frame is new (:class:`NewFrameTracker`) and the
image code of the last new frame is held in between
(:class:`~parkour_torchrl.modules.encoders.HeldFrameBackbone`). One difference: EP also
holds the latent and yaw in between; here the GRU steps on every policy step (TorchRL's
``GRUModule`` has no conditional step), on the held code and the step's proprio.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Categorical, Composite
from torchrl.envs import Compose, InitTracker, TensorDictPrimer, Transform

from parkour_torchrl import layout
from parkour_torchrl.errors import CheckpointError, ConfigError
from parkour_torchrl.modules.actors import MoEActor
from parkour_torchrl.modules.auxiliary import NetworkActor
from parkour_torchrl.modules.encoders import DepthBackbone, DepthEncoder
from parkour_torchrl.modules.teacher import (
    ACTOR_PROPRIO_KEY,
    PROPRIO_HISTORY_KEY,
    Concat,
    TeacherModel,
    teacher_env_transforms,
)

__all__ = [
    "DEPTH_CODE_KEY",
    "DEPTH_FRESH_KEY",
    "DEPTH_GRU_STATE_KEY",
    "DEPTH_LATENT_KEY",
    "DAggerPolicy",
    "EstimatedHeading",
    "NewFrameTracker",
    "STUDENT_ACTION_KEY",
    "STUDENT_ACTOR_INPUT_KEY",
    "STUDENT_HEADING_KEY",
    "STUDENT_PHYS_LATENT_KEY",
    "STUDENT_ROBOT_LATENT_KEY",
    "StudentModel",
    "YAW_ESTIMATE_KEY",
    "YAW_OK_KEY",
    "YAW_REPLACE_THRESHOLD",
    "constant_depth_policy",
    "load_teacher_checkpoint",
    "make_teacher_labeler",
    "student_env_transforms",
]

# EP legged_robot.py, step: extras["delta_yaw_ok"] = delta_yaw < 0.6.
YAW_REPLACE_THRESHOLD: float = 0.6

DEPTH_LATENT_KEY: NestedKey = "depth_latent"
YAW_ESTIMATE_KEY: NestedKey = "yaw_estimate"
DEPTH_GRU_STATE_KEY: NestedKey = "depth_gru_state"
DEPTH_FRESH_KEY: NestedKey = "depth_fresh"
DEPTH_CODE_KEY: NestedKey = "depth_code"
STUDENT_HEADING_KEY: NestedKey = ("student", "heading")
YAW_OK_KEY: NestedKey = ("student", "yaw_ok")
STUDENT_PHYS_LATENT_KEY: NestedKey = ("student", "phys_latent")
STUDENT_ROBOT_LATENT_KEY: NestedKey = ("student", "robot_latent")
STUDENT_ACTOR_INPUT_KEY: NestedKey = ("student", "actor_input")
STUDENT_ACTION_KEY: NestedKey = "action"

# Actor-input components in layout order, mapped to the key that holds each in phase 2.
PHASE2_ACTOR_INPUT_KEYS: dict[str, NestedKey] = {
    "proprio": ACTOR_PROPRIO_KEY,
    "heading": STUDENT_HEADING_KEY,
    "perception_latent": DEPTH_LATENT_KEY,
    "phys_latent": STUDENT_PHYS_LATENT_KEY,
    "robot_latent": STUDENT_ROBOT_LATENT_KEY,
    "proprio_history": PROPRIO_HISTORY_KEY,
}
assert tuple(PHASE2_ACTOR_INPUT_KEYS) == tuple(name for name, _ in layout.ACTOR_INPUT_LAYOUT)


class EstimatedHeading(nn.Module):
    """The student's heading: the estimated yaw where ``|delta_yaw| < threshold``, else the oracle's.

    The test reads the oracle's first entry (delta_yaw to the current goal) and both
    entries are replaced together, as EP does (``obs_student[delta_yaw_ok, 6:8] =
    yaw.detach()[delta_yaw_ok]``, ``on_policy_runner.py``, ``learn_vision``). EP's
    own test is one-sided (``delta_yaw < 0.6``), which also replaces the heading for
    any large *negative* delta_yaw; here it is symmetric, ``|delta_yaw| < 0.6``. With
    ``threshold=math.inf`` the estimate is used everywhere (deployment: no oracle).

    Args:
        threshold: the bound on ``|delta_yaw|`` below which the estimate is used.

    Examples:
        >>> import torch
        >>> heading, ok = EstimatedHeading()(torch.tensor([[0.1, 0.2], [1.0, 0.9]]), torch.zeros(2, 2))
        >>> heading, ok.squeeze(-1)
        (tensor([[0.0000, 0.0000],
                [1.0000, 0.9000]]), tensor([ True, False]))
    """

    def __init__(self, threshold: float = YAW_REPLACE_THRESHOLD) -> None:
        super().__init__()
        if not threshold > 0:
            raise ValueError(f"threshold must be > 0, got {threshold}")
        self.threshold = float(threshold)

    def forward(self, oracle: torch.Tensor, estimate: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        ok = oracle[..., :1].abs() < self.threshold
        # detached: EP trains the yaw head by the yaw loss only, not through the actor
        return torch.where(ok, estimate.detach(), oracle), ok


class NewFrameTracker(Transform):
    """Flags the steps whose camera frame is new: ``fresh_key`` ``(..., 1)`` bool, before the depth pipeline.

    The env holds a capture over ``update_interval`` policy steps and hands out the same
    frame on each; a frame is new where the raw image differs from the one the env
    handed out the step before, or after a reset. Place it before the depth pipeline
    (which overwrites the raw image and, in train mode, redraws its noise every step).
    :class:`~parkour_torchrl.modules.encoders.HeldFrameBackbone` runs the CNN on those
    steps only.

    Args:
        in_key: the raw depth image.
        fresh_key: where the flag is written.

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from torchrl.envs import TransformedEnv
        >>> flat = {"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]}
        >>> env = TransformedEnv(ParkourEnv(1, terrain=flat, depth_camera=True, seed=0), NewFrameTracker())
        >>> fresh = env.rollout(11)["depth_fresh"].reshape(-1)
        >>> fresh.nonzero().squeeze(-1).tolist()  # the reset's frame; a capture every 5 steps, handed out one late
        [0, 10]
        >>> env.close()
    """

    def __init__(self, in_key: NestedKey = layout.DEPTH_KEY, fresh_key: NestedKey = DEPTH_FRESH_KEY) -> None:
        super().__init__(in_keys=[in_key], out_keys=[fresh_key])
        self._last: torch.Tensor | None = None

    def _fresh(self, depth: torch.Tensor, reset: torch.Tensor | None) -> torch.Tensor:
        lead = depth.shape[:-3]
        if self._last is None or self._last.shape != depth.shape:
            fresh = torch.ones(*lead, dtype=torch.bool, device=depth.device)
        else:
            fresh = (depth != self._last).flatten(len(lead)).any(-1)
        if reset is not None:
            reset = reset.reshape(lead).to(depth.device)
            fresh = fresh | reset
            self._last = depth.clone() if self._last is None or self._last.shape != depth.shape else \
                torch.where(reset.reshape(*lead, 1, 1, 1), depth, self._last)
        else:
            self._last = depth.clone()
        return fresh.unsqueeze(-1)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_keys[0], self._fresh(next_tensordict.get(self.in_keys[0]), None))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        depth = tensordict_reset.get(self.in_keys[0])
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            reset = torch.ones(depth.shape[:-3], dtype=torch.bool, device=depth.device)
        tensordict_reset.set(self.out_keys[0], self._fresh(depth, reset))
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict  # reached only through _step and _reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        image = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Categorical(2, dtype=torch.bool, device=image.device,
                                                         shape=(*image.shape[:-3], 1))
        return observation_spec


class _PadToRobotLatent(nn.Module):
    # The velocity estimate (3) padded with zeros to the robot latent (9), as priv_robot is.
    def __init__(self, estimator: nn.Module) -> None:
        super().__init__()
        self.estimator = estimator

    def forward(self, proprio: torch.Tensor) -> torch.Tensor:
        velocity = self.estimator(proprio)
        return nn.functional.pad(velocity, (0, layout.ROBOT_LATENT_DIM - velocity.shape[-1]))


def load_teacher_checkpoint(
    path: str | Path, map_location: str | torch.device = "cpu", *, actor: nn.Module | None = None
) -> TeacherModel:
    """The :class:`TeacherModel` of a teacher-recipe checkpoint, or a :class:`CheckpointError` naming ``path``.

    Refuses a missing or unreadable file, a checkpoint without networks, and one of
    another kind of model (a student's), before anything else is built. ``actor``: for a
    teacher whose actor is a network, a fresh one of its class (:meth:`TeacherModel.from_config`).

    Examples:
        >>> load_teacher_checkpoint("/nonexistent/last.pt")
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.CheckpointNotFoundError: no teacher checkpoint at /nonexistent/last.pt
    """
    from parkour_torchrl.errors import CheckpointNotFoundError
    from parkour_torchrl.utils.checkpoint import load_checkpoint, load_model_state

    if not Path(path).is_file():
        raise CheckpointNotFoundError(f"no teacher checkpoint at {path}")
    checkpoint = load_checkpoint(path)
    config = checkpoint.get("model_config")
    if not isinstance(config, Mapping) or "model" not in checkpoint:
        raise CheckpointError(f"{path} is not a teacher checkpoint: it holds no 'model'/'model_config' entry")
    kind = config.get("kind", "teacher")
    if kind != "teacher":
        raise CheckpointError(f"{path} is a {kind} checkpoint, not a teacher checkpoint of recipes/ppo_teacher.py")
    try:
        model = TeacherModel.from_config(config, actor=actor)
    except (ValueError, TypeError) as err:
        if isinstance(err, ConfigError) and ("actor_module" in config or actor is not None):
            raise  # the network actor is missing or of another class: the error says which
        raise CheckpointError(f"{path} is not a teacher checkpoint: its model_config does not build one ({err})") from err
    load_model_state(model, checkpoint, path=path)
    return model.to(map_location)


class StudentModel(nn.Module):
    """The depth student: a copy of the teacher's actor on depth, ROA and estimated velocity.

    Attributes:
        depth_encoder: the :class:`~parkour_torchrl.modules.DepthEncoder` (CNN + GRU
            hidden 512, Tanh latent 32 and ``1.5 * tanh`` yaw 2; new weights).
        history_encoder: a copy of the teacher's ROA history encoder, writing
            :data:`STUDENT_PHYS_LATENT_KEY`; trained by DAgger (EP's ``depth_actor``
            is a deep copy of the actor, its history encoder included).
        velocity_estimator: a copy of the teacher's velocity estimator, padded to 9,
            writing :data:`STUDENT_ROBOT_LATENT_KEY`; frozen (its parameters do not
            require grad): it was fit to the true velocity in phase 1, and DAgger's
            action loss would turn its output into something that is no velocity.
        actor: a copy of the teacher's actor network (MoE, MLP or the teacher's own network) reading
            :data:`STUDENT_ACTOR_INPUT_KEY`, writing ``"action"`` (and ``("moe", ...)``).
        policy: all of the above in order (a :class:`~tensordict.nn.TensorDictSequential`),
            the module a collector runs.
        config: the plain-dict configuration accepted by :meth:`from_config`.

    Reads ``"depth"`` (processed, ``(..., 1, 58, 87)``), ``("actor", "proprio")``,
    ``("actor", "proprio_history")``, ``"heading"`` (the oracle: only where
    ``|delta_yaw| >= yaw_threshold``), ``"is_init"``, ``"depth_gru_state"`` and, where the
    env transforms give them, ``"depth_fresh"`` and the held image code ``"depth_code"``
    (without them the CNN runs on every step); writes ``"depth_latent"``,
    ``"yaw_estimate"``, ``("next", "depth_gru_state")``, ``("next", "depth_code")``, the
    ``("student", ...)`` entries and ``"action"``.

    A teacher whose actor is a network (``TeacherModel(my_net)``) gives a student with a
    copy of that network; reloading such a student takes a fresh network of its class,
    as the teacher does: ``StudentModel.from_checkpoint(path, actor=MyNet())``.

    Args:
        teacher: the teacher whose networks are copied (left unchanged).
        hidden_size: the GRU's hidden size (512).
        yaw_threshold: see :class:`EstimatedHeading`; ``math.inf`` always uses the estimate.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules.teacher import TeacherModel, example_teacher_observation
        >>> teacher = TeacherModel("mlp_small")
        >>> student = StudentModel.from_teacher(teacher)
        >>> td = example_teacher_observation(4)
        >>> td["depth"] = torch.zeros(4, 1, 58, 87)
        >>> td["is_init"] = torch.ones(4, 1, dtype=torch.bool)
        >>> td = student.policy(td)
        >>> td["action"].shape, td["yaw_estimate"].shape, td["next", "depth_gru_state"].shape
        (torch.Size([4, 12]), torch.Size([4, 2]), torch.Size([4, 1, 512]))
        >>> clone = StudentModel.from_config(student.config)
        >>> clone.load_state_dict(student.state_dict())
        <All keys matched successfully>
    """

    def __init__(
        self,
        teacher: TeacherModel,
        *,
        hidden_size: int = 512,
        yaw_threshold: float = YAW_REPLACE_THRESHOLD,
    ) -> None:
        super().__init__()
        self.depth_encoder = DepthEncoder(
            proprio_key=ACTOR_PROPRIO_KEY, latent_key=DEPTH_LATENT_KEY, yaw_key=YAW_ESTIMATE_KEY,
            recurrent_state_key=DEPTH_GRU_STATE_KEY, hidden_size=hidden_size,
            fresh_key=DEPTH_FRESH_KEY, code_key=DEPTH_CODE_KEY,
        )
        self.history_encoder = TensorDictModule(
            copy.deepcopy(teacher.history_encoder.module), in_keys=[PROPRIO_HISTORY_KEY],
            out_keys=[STUDENT_PHYS_LATENT_KEY],
        )
        self.velocity_estimator = TensorDictModule(
            _PadToRobotLatent(copy.deepcopy(teacher.velocity_estimator.module)), in_keys=[ACTOR_PROPRIO_KEY],
            out_keys=[STUDENT_ROBOT_LATENT_KEY],
        )
        self.velocity_estimator.requires_grad_(False)
        self.heading = TensorDictModule(
            EstimatedHeading(yaw_threshold), in_keys=[layout.HEADING_KEY, YAW_ESTIMATE_KEY],
            out_keys=[STUDENT_HEADING_KEY, YAW_OK_KEY],
        )
        actor_input = TensorDictModule(
            Concat(), in_keys=list(PHASE2_ACTOR_INPUT_KEYS.values()), out_keys=[STUDENT_ACTOR_INPUT_KEY]
        )
        self.actor = _copy_actor(teacher.actor)
        self.policy = TensorDictSequential(
            self.depth_encoder, self.history_encoder, self.velocity_estimator, self.heading, actor_input, self.actor
        )
        self.config: dict[str, Any] = {
            "kind": "student",
            "actor_name": teacher.config["actor_name"],
            "actor_kwargs": dict(teacher.config["actor_kwargs"]),
            "teacher_config": copy.deepcopy(dict(teacher.config)),
            "hidden_size": hidden_size,
            "yaw_threshold": float(yaw_threshold),
        }

    @property
    def name(self) -> str:
        return self.config["actor_name"]

    @classmethod
    def from_teacher(
        cls,
        teacher: TeacherModel | str | Path,
        *,
        hidden_size: int = 512,
        yaw_threshold: float = YAW_REPLACE_THRESHOLD,
        actor: nn.Module | None = None,
    ) -> StudentModel:
        """A student initialised from a teacher, given as a :class:`TeacherModel` or a checkpoint path.

        Args:
            teacher: the teacher, or its checkpoint (``checkpoints/last.pt`` of
                ``recipes/ppo_teacher.py``, or a weights-only copy).
            hidden_size: the GRU's hidden size.
            yaw_threshold: see :class:`EstimatedHeading`.
            actor: for a checkpoint of a teacher whose actor is a network, a fresh
                network of its class (see :meth:`TeacherModel.from_config`).

        Raises:
            CheckpointError: a missing, unreadable or non-teacher checkpoint, naming the path.
        """
        if not isinstance(teacher, TeacherModel):
            teacher = load_teacher_checkpoint(teacher, actor=actor)
        device = next(teacher.parameters()).device
        return cls(teacher, hidden_size=hidden_size, yaw_threshold=yaw_threshold).to(device)

    @classmethod
    def from_config(cls, config: Mapping[str, Any], *, actor: nn.Module | None = None) -> StudentModel:
        """Rebuilds the networks described by ``config`` (see :attr:`config`; the weights are new).

        ``actor``: for a student of a network actor, a fresh network of its class.
        """
        if config.get("kind") != "student" or "teacher_config" not in config:
            raise ValueError(f"not a student model config: {dict(config)}")
        teacher = TeacherModel.from_config(config["teacher_config"], actor=actor)
        return cls(teacher, hidden_size=config.get("hidden_size", 512),
                   yaw_threshold=config.get("yaw_threshold", YAW_REPLACE_THRESHOLD))

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, map_location: str | torch.device = "cpu", *, actor: nn.Module | None = None
    ) -> StudentModel:
        """The student of a ``recipes/student.py`` checkpoint, with its weights (``actor``: see :meth:`from_config`)."""
        from parkour_torchrl.utils.checkpoint import load_checkpoint, load_model_state

        checkpoint = load_checkpoint(path)
        config = checkpoint.get("model_config")
        if not isinstance(config, Mapping) or config.get("kind") != "student":
            raise CheckpointError(f"{path} is not a student checkpoint of recipes/student.py")
        model = cls.from_config(config, actor=actor)
        load_model_state(model, checkpoint, path=path)
        return model.to(map_location)

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """The :class:`~torchrl.envs.TensorDictPrimer` that puts the zero GRU state in the env's reset."""
        return self.depth_encoder.make_tensordict_primer()

    def trainable_parameters(self) -> list[nn.Parameter]:
        """What DAgger trains (EP's ``depth_actor_optimizer``): depth encoder, history encoder and actor."""
        return [p for p in self.parameters() if p.requires_grad]

    def parameter_groups(self, image_lr: float | None = None) -> list[dict[str, Any]]:
        """:meth:`trainable_parameters` as optimizer groups: the CNN's, ``"image"``, at ``image_lr`` (None: one, EP).

        Examples:
            >>> from parkour_torchrl.modules.teacher import TeacherModel
            >>> groups = StudentModel(TeacherModel("mlp_small")).parameter_groups(1e-4)
            >>> [(g.get("name"), g.get("lr")) for g in groups]
            [('image', 0.0001), (None, None)]
            >>> sum(p.numel() for p in groups[0]["params"])  # the CNN: Linear(62400, 128) is 8.0M of it
            8010784
        """
        if image_lr is None:
            return [{"params": self.trainable_parameters()}]
        params = self.trainable_parameters()
        image = {id(p) for m in self.modules() if isinstance(m, DepthBackbone) for p in m.image.parameters()}
        return [{"params": [p for p in params if id(p) in image], "lr": float(image_lr), "name": "image"},
                {"params": [p for p in params if id(p) not in image]}]

    def deploy(self) -> StudentModel:
        """Switches the heading to the estimate everywhere (no oracle on the robot) and to eval mode."""
        self.heading.module.threshold = math.inf
        return self.eval()


def make_teacher_labeler(teacher: TeacherModel, physics: str = "privileged") -> TensorDictSequential:
    """The teacher's networks that label the student's states: its action mean at ``"loc"``.

    The teacher's own modules (not copies): the scandots encoder, the physics latent,
    the 591-wide input and the actor, without the Gaussian head (the label is the
    mean, the deterministic action).

    Args:
        teacher: the teacher.
        physics: where the teacher's physics latent comes from: ``"privileged"``
            (its physics encoder on ``priv_phys``, as the teacher was trained to act)
            or ``"history"`` (its ROA history encoder on the proprio history, as EP
            labels: ``act_inference(obs, hist_encoding=True)`` in ``learn_vision``;
            sound once ROA has run, EP's 2000 iterations on, but not for a teacher
            of a few hundred iterations, whose history encoder has had few updates).

    Examples:
        >>> from parkour_torchrl.modules.teacher import example_teacher_observation
        >>> teacher = TeacherModel("mlp_small")
        >>> labeler = make_teacher_labeler(teacher, physics="history")
        >>> labeler(example_teacher_observation(3))["loc"].shape
        torch.Size([3, 12])
    """
    from parkour_torchrl.modules.teacher import PHYS_LATENT_KEY

    if physics == "privileged":
        physics_module = teacher.physics_encoder
    elif physics == "history":
        physics_module = TensorDictModule(teacher.history_encoder.module, in_keys=[PROPRIO_HISTORY_KEY],
                                          out_keys=[PHYS_LATENT_KEY])
    else:
        raise ValueError(f"physics must be 'privileged' or 'history', got {physics!r}")
    scandots, actor_input = teacher.policy[0], teacher.policy[2]
    return TensorDictSequential(scandots, physics_module, actor_input, teacher.actor)


class DAggerPolicy(TensorDictModuleBase):
    """The policy a DAgger collection runs: the student, whose action the teacher's replaces while ``teacher_acts``.

    The student runs on every step either way (its GRU state, held image code and yaw
    estimate carry on, and the update trains it on the same states); with
    ``teacher_acts`` the teacher's deterministic action (``labeler``'s ``"loc"``) is the
    ``"action"`` the env takes; ``"student_action"`` holds the student's either way. EP's ``learn_vision`` steps ``actions_teacher`` while
    ``it < num_pretrain_iter`` (0 in its committed runner) and the student's after.

    Args:
        student: the student policy (:attr:`StudentModel.policy`), writing ``"action"``.
        labeler: :func:`make_teacher_labeler`'s module, writing ``"loc"``.
        teacher_acts: whether the teacher's action steps the env (switch it between batches).

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules.teacher import TeacherModel, example_teacher_observation
        >>> teacher = TeacherModel("mlp_small")
        >>> policy = DAggerPolicy(StudentModel(teacher).policy, make_teacher_labeler(teacher), teacher_acts=True)
        >>> td = example_teacher_observation(2)
        >>> td["depth"], td["is_init"] = torch.zeros(2, 1, 58, 87), torch.ones(2, 1, dtype=torch.bool)
        >>> td = policy(td)
        >>> torch.equal(td["action"], make_teacher_labeler(teacher)(td.clone())["loc"]), td["student_action"].shape
        (True, torch.Size([2, 12]))
    """

    def __init__(self, student: TensorDictModuleBase, labeler: TensorDictModuleBase, *, teacher_acts: bool = False):
        super().__init__()
        self.student, self.labeler = student, labeler
        self.teacher_acts = bool(teacher_acts)
        self.in_keys = list(dict.fromkeys([*student.in_keys, *labeler.in_keys]))
        self.out_keys = list(dict.fromkeys([*student.out_keys, "student_action"]))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.student(tensordict)
        # written either way: a collector's batches keep one set of keys
        tensordict.set("student_action", tensordict.get(STUDENT_ACTION_KEY))
        if self.teacher_acts:
            with torch.no_grad():
                labels = self.labeler(tensordict.select(*self.labeler.in_keys, strict=True)).get("loc")
            tensordict.set(STUDENT_ACTION_KEY, labels)
        return tensordict


class _ConstantImage(nn.Module):
    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = float(value)

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        return torch.full_like(depth, self.value)


def constant_depth_policy(policy: TensorDictModuleBase, value: float = 0.5,
                          depth_key: NestedKey = layout.DEPTH_KEY) -> TensorDictSequential:
    """``policy`` with its (processed) depth image replaced by a constant: does the student use its camera?

    Args:
        policy: the student policy.
        value: the constant, in the processed image's units (``[-0.5, 0.5]``; 0.5 is
            the far clip everywhere: a scene with nothing in sight).
        depth_key: the image entry, overwritten in the tensordict the policy reads.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules.teacher import TeacherModel, example_teacher_observation
        >>> student = StudentModel(TeacherModel("mlp_small"))
        >>> td = example_teacher_observation(2)
        >>> td["depth"], td["is_init"] = torch.rand(2, 1, 58, 87), torch.ones(2, 1, dtype=torch.bool)
        >>> bool((constant_depth_policy(student.policy)(td)["depth"] == 0.5).all())
        True
    """
    return TensorDictSequential(TensorDictModule(_ConstantImage(value), in_keys=[depth_key], out_keys=[depth_key]),
                                policy)


def _copy_actor(actor: TensorDictModuleBase) -> TensorDictModuleBase:
    # A copy of the teacher's actor network, rewired to the student's input and "action".
    # The first layer keeps the teacher's input-gradient columns (perception and physics
    # latents): those are the student's trained inputs too (the heading enters detached,
    # the velocity estimator is frozen).
    if isinstance(actor, MoEActor):
        return MoEActor(copy.deepcopy(actor.net), in_keys=[STUDENT_ACTOR_INPUT_KEY], out_keys=[STUDENT_ACTION_KEY])
    if isinstance(actor, NetworkActor):
        return actor.with_keys([STUDENT_ACTOR_INPUT_KEY], [STUDENT_ACTION_KEY])
    if isinstance(actor, TensorDictModule):
        return TensorDictModule(copy.deepcopy(actor.module), in_keys=[STUDENT_ACTOR_INPUT_KEY],
                                out_keys=[STUDENT_ACTION_KEY])
    raise TypeError(f"cannot copy a teacher actor of type {type(actor).__name__}")


def student_env_transforms(
    student: StudentModel,
    *,
    noise: bool = True,
    depth_mode: str = "train",
    depth_seed: int | None = None,
) -> Compose:
    """The env transforms the student needs, after a ``ParkourEnv(depth_camera=True)``.

    In order: the teacher's proprio transforms (:func:`teacher_env_transforms`: the
    paper's noise and contact flips with ``noise``, the noisy proprio vector and its
    history, episode return and length), :class:`NewFrameTracker` (which steps bring a
    new frame, for the student's CNN), the depth pipeline
    (:func:`~parkour_torchrl.transforms.make_depth_pipeline`, ``"train"``: EP's noisy
    depth for DAgger; ``"deploy"``: the robot's), torchrl's
    :class:`~torchrl.envs.InitTracker` (``"is_init"``, where the GRU state restarts)
    and the student's GRU-state primer.

    Examples:
        >>> from parkour_torchrl.modules.teacher import TeacherModel
        >>> t = student_env_transforms(StudentModel(TeacherModel("mlp_small")))
        >>> [type(x).__name__ for x in t][-3:]
        ['DepthPipeline', 'InitTracker', 'TensorDictPrimer']
    """
    from parkour_torchrl.transforms import make_depth_pipeline

    transforms = teacher_env_transforms(noise=noise)
    for transform in (NewFrameTracker(), make_depth_pipeline(depth_mode, seed=depth_seed), InitTracker(),
                      student.make_tensordict_primer()):
        transforms.append(transform)
    return transforms
