"""The phase-2 DAgger loss: the depth student regresses the teacher's actions and the heading.

Extreme Parkour (EP) distils its depth student in ``rsl_rl/runners/on_policy_runner.py``,
``learn_vision``: the student acts, the teacher labels the same states from its
privileged observations (``act_inference``, deterministic), and
``rsl_rl/algorithms/ppo.py``, ``update_depth_actor``, takes one Adam step on
``action loss + yaw loss`` over the iteration's whole segment.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey, expand_right
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import GRUModule, set_recurrent_mode
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss

from parkour_torchrl import layout
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules.auxiliary import aux_loss_keys, aux_loss_terms
from parkour_torchrl.modules.student import DEPTH_CODE_KEY, STUDENT_ACTION_KEY, YAW_ESTIMATE_KEY, YAW_OK_KEY
from parkour_torchrl.objectives.update import gradient_step

__all__ = ["DAggerLoss", "dagger_update", "depth_code_metrics"]


def _restart_states_at_episode_starts(tensordict: TensorDictBase, module: TensorDictModuleBase) -> None:
    # TorchRL's GRUModule in recurrent mode starts each trajectory of a segment from
    # the state stored at its first step and zeroes only in step-by-step mode. The
    # collector's primer stores zeros at a reset, but a batch assembled otherwise
    # (a replay buffer, a hand-made segment) may not: zero them here, so that an
    # episode start always restarts the GRU, in both modes alike.
    if "is_init" not in tensordict.keys():
        return
    is_init = tensordict.get("is_init")
    for rnn in (m for m in module.modules() if isinstance(m, GRUModule)):
        state_key = rnn.in_keys[1]
        state = tensordict.get(state_key, None)
        if state is not None:
            tensordict.set(state_key, torch.where(expand_right(is_init, state.shape), 0.0, state))


class DAggerLoss(LossModule):
    """DAgger: the student's action against the frozen teacher's deterministic one, plus the yaw term.

    The output holds

    * ``loss_action``: ``action_coeff * mean((a_student - sg(a_teacher))**2)``, the
      teacher run on the same states from its privileged observations, in eval mode
      (no MoE routing noise), its mean action (``teacher_output``, ``"loc"``),
      without gradients. The labels are also written into the input tensordict at
      ``teacher_action``;
    * ``loss_yaw``: ``yaw_coeff * mean((yaw_estimate - heading)**2)``, the depth
      encoder's yaw head against the oracle heading (every step, whether or not the
      estimate replaced the oracle in the actor input);
    * ``loss_<name>`` for every auxiliary loss the student's modules declare
      (:mod:`parkour_torchrl.modules.auxiliary`), times ``aux_coeff``: for a MoE student
      ``loss_moe_aux``, its load-balancing loss (``("moe", "aux_loss")``, already
      weighted by the layer's ``importance_weight``); none for an MLP student;
    * ``yaw_ok_fraction`` (no gradient): the share of steps whose heading was the estimate;
    * ``yaw_error_where_used`` (no gradient): the yaw term's ``loss_function`` over those
      steps only (the whole-batch term also counts robots turned far from their goal,
      whose ``|delta_yaw|`` the ``1.5 * tanh`` head cannot reach).

    Sum the ``loss_*`` entries and backpropagate once. EP's distance is the per-step
    Euclidean norm (``(a_t - a_s).norm(p=2, dim=1).mean()``); here it is
    ``loss_function`` of :func:`torchrl.objectives.utils.distance_loss` (``"l2"``: the
    mean squared error), which weighs large errors more and is the figure logged.

    A tensordict with two or more batch dimensions is read as ``(..., envs, time)``
    segments and the student runs under :func:`torchrl.modules.set_recurrent_mode`:
    its GRU starts from the state stored at each segment's first step (what the
    collector carried over from the previous iteration), restarts where ``"is_init"``
    is set, and is unrolled over the segment, so the gradient flows through time
    within it and stops at its start (EP: ``detach_hidden_states`` once per
    iteration). A one-dimensional batch is one step per entry.

    Args:
        student: the student policy (:attr:`StudentModel.policy
            <parkour_torchrl.modules.student.StudentModel>`), writing ``action``,
            ``yaw_estimate`` (and ``("moe", "aux_loss")``).
        teacher: the teacher policy (:attr:`TeacherModel.policy
            <parkour_torchrl.modules.teacher.TeacherModel>`, or
            :func:`~parkour_torchrl.modules.student.make_teacher_labeler` for EP's
            history-encoder physics latent); kept in eval mode and never given
            gradients. ``None``: the labels are read from ``teacher_action``.

    Keyword Args:
        action_coeff: weight of the action term.
        yaw_coeff: weight of the yaw term.
        aux_coeff: weight of the student's auxiliary losses (the MoE's load-balancing
            term for the zoo).
        loss_function: ``"l2"``, ``"l1"`` or ``"smooth_l1"``.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules.student import StudentModel
        >>> from parkour_torchrl.modules.teacher import TeacherModel, example_teacher_observation
        >>> teacher = TeacherModel("moe")
        >>> student = StudentModel.from_teacher(teacher)
        >>> loss = DAggerLoss(student.policy, teacher.policy)
        >>> td = example_teacher_observation(4 * 5).reshape(4, 5)      # 4 envs x 5 steps
        >>> td["depth"] = torch.zeros(4, 5, 1, 58, 87)
        >>> td["is_init"] = torch.zeros(4, 5, 1, dtype=torch.bool)
        >>> out = loss(td)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_action', 'loss_moe_aux', 'loss_yaw']
        >>> sum(out[k] for k in loss.loss_keys).backward()
        >>> any(p.grad is not None for p in teacher.parameters())
        False
    """

    @dataclass
    class _AcceptedKeys:
        """The entries the loss reads and writes.

        Attributes:
            action: the student's action (written by the student).
            teacher_output: the teacher's entry read as its deterministic action (its
                Gaussian mean, ``"loc"``, written by the teacher policy and by
                :func:`~parkour_torchrl.modules.student.make_teacher_labeler`).
            teacher_action: where the teacher's labels are written (read when no teacher is given).
            yaw: the student's yaw estimate (written by the student).
            yaw_target: the oracle heading (the env's ``"heading"``).
            yaw_ok: whether the estimate replaced the oracle (written by the student).
        """

        action: NestedKey = STUDENT_ACTION_KEY
        teacher_output: NestedKey = "loc"
        teacher_action: NestedKey = "teacher_action"
        yaw: NestedKey = YAW_ESTIMATE_KEY
        yaw_target: NestedKey = layout.HEADING_KEY
        yaw_ok: NestedKey = YAW_OK_KEY

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        student: TensorDictModuleBase,
        teacher: TensorDictModuleBase | None = None,
        *,
        action_coeff: float = 1.0,
        yaw_coeff: float = 1.0,
        aux_coeff: float = 1.0,
        loss_function: str = "l2",
    ) -> None:
        for name, value in (("action_coeff", action_coeff), ("yaw_coeff", yaw_coeff), ("aux_coeff", aux_coeff)):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
        if loss_function not in ("l2", "l1", "smooth_l1"):
            raise ValueError(f"loss_function must be 'l2', 'l1' or 'smooth_l1', got {loss_function!r}")
        super().__init__()
        self.student = student
        self.teacher = teacher
        self.action_coeff = float(action_coeff)
        self.yaw_coeff = float(yaw_coeff)
        self.aux_coeff = float(aux_coeff)
        self.loss_function = loss_function
        self._aux_loss_keys = aux_loss_keys(student)
        clashes = sorted(name for name in self._aux_loss_keys if name in ("action", "yaw"))
        if clashes:
            raise ConfigError(f"auxiliary loss names {clashes} would overwrite DAgger's loss_action/loss_yaw")
        if teacher is not None:
            teacher.eval()

    def train(self, mode: bool = True) -> DAggerLoss:
        # The teacher labels deterministically whatever mode the student trains in:
        # a MoE teacher in training mode would add routing noise to its labels.
        super().train(mode)
        if self.teacher is not None:
            self.teacher.eval()
        return self

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def loss_keys(self) -> list[str]:
        """The ``loss_*`` entries of the output (what to sum and backpropagate)."""
        return ["loss_action", "loss_yaw", *(f"loss_{name}" for name in self._aux_loss_keys)]

    @property
    def out_keys(self) -> list[str]:
        return [*self.loss_keys, "yaw_ok_fraction", "yaw_error_where_used"]

    @property
    def in_keys(self) -> list[NestedKey]:
        """The entries :meth:`forward` reads: the student's and the teacher's inputs and the yaw target."""
        keys = [*self.student.in_keys, self.tensor_keys.yaw_target]
        keys += list(self.teacher.in_keys) if self.teacher is not None else [self.tensor_keys.teacher_action]
        return list(dict.fromkeys(keys))

    def label(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The teacher's deterministic action on ``tensordict``'s states (no gradient), also written at ``teacher_action``."""
        if self.teacher is None:
            return tensordict.get(self.tensor_keys.teacher_action)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = self.teacher(tensordict.select(*self.teacher.in_keys, strict=True))
        labels = out.get(self.tensor_keys.teacher_output)
        tensordict.set(self.tensor_keys.teacher_action, labels)
        return labels

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        target = self.label(tensordict)
        student_in = tensordict.select(*self.student.in_keys, strict=False)
        recurrent = tensordict.ndim >= 2
        if recurrent:
            _restart_states_at_episode_starts(student_in, self.student)
        # (..., envs, time): unroll the GRU over each segment (see the class docstring)
        with set_recurrent_mode(recurrent):
            out = self.student(student_in)
        action = out.get(keys.action)
        loss_action = distance_loss(action, target.detach(), self.loss_function).mean()
        loss_yaw = distance_loss(out.get(keys.yaw), tensordict.get(keys.yaw_target).detach(), self.loss_function).mean()
        td_out = TensorDict({"loss_action": self.action_coeff * loss_action, "loss_yaw": self.yaw_coeff * loss_yaw})
        for name, term in aux_loss_terms(out, self._aux_loss_keys).items():
            td_out.set(name, self.aux_coeff * term)
        ok = out.get(keys.yaw_ok, None)
        if ok is not None:
            td_out.set("yaw_ok_fraction", ok.float().mean().detach())
            # The yaw error where the estimate is used: the whole-batch figure is dominated
            # by robots turned far from their goal (|delta_yaw| beyond the head's 1.5 rad).
            with torch.no_grad():
                error = distance_loss(out.get(keys.yaw), tensordict.get(keys.yaw_target), self.loss_function)
                mask = ok.expand_as(error)
                td_out.set("yaw_error_where_used", error[mask].mean() if mask.any() else error.new_zeros(()))
        return td_out


def dagger_update(
    segment: TensorDictBase,
    loss: DAggerLoss,
    optimizer: torch.optim.Optimizer,
    *,
    max_grad_norm: float | None = 1.0,
    distributed: bool = False,
) -> dict[str, float]:
    """One DAgger step on an iteration's ``(envs, time)`` segment, as EP's ``update_depth_actor``.

    One gradient step on the sum of the loss terms over the whole segment (the GRU
    unrolled over it), the gradient norm of the optimizer's parameters clipped to
    ``max_grad_norm`` (EP clips the depth actor's and encoder's at 1.0).

    Args:
        segment: the collector's batch, shape ``(envs, time)``.
        loss: the :class:`DAggerLoss`.
        optimizer: over the student's trainable parameters
            (:meth:`~parkour_torchrl.modules.student.StudentModel.trainable_parameters`).
        max_grad_norm: the clip; ``None`` does not clip.
        distributed: average the gradient over the ``torch.distributed`` ranks before
            the clip (:func:`~parkour_torchrl.objectives.update.gradient_step`), so that
            every rank takes the same step.

    Returns:
        The loss entries as floats, plus ``loss`` (their sum) and ``grad_norm`` (before clipping).

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules.student import StudentModel
        >>> from parkour_torchrl.modules.teacher import TeacherModel, example_teacher_observation
        >>> teacher = TeacherModel("mlp_small")
        >>> student = StudentModel.from_teacher(teacher, hidden_size=16)
        >>> td = example_teacher_observation(2 * 3).reshape(2, 3)
        >>> td["depth"] = torch.zeros(2, 3, 1, 58, 87)
        >>> td["is_init"] = torch.zeros(2, 3, 1, dtype=torch.bool)
        >>> optimizer = torch.optim.Adam(student.trainable_parameters(), lr=1e-3)
        >>> sorted(dagger_update(td, DAggerLoss(student.policy, teacher.policy), optimizer))
        ['grad_norm', 'loss', 'loss_action', 'loss_yaw', 'yaw_error_where_used', 'yaw_ok_fraction']
    """
    out = loss(segment)
    total = sum(out.get(key) for key in loss.loss_keys)
    (norm,) = gradient_step(total, [optimizer], max_grad_norm, distributed=distributed)
    metrics = {key: float(value) for key, value in out.detach().items()}
    metrics["loss"] = float(total.detach())
    metrics["grad_norm"] = float(norm)
    return metrics


def depth_code_metrics(batch: TensorDictBase, code_key: NestedKey = ("next", DEPTH_CODE_KEY)) -> dict[str, float]:
    """Whether the student's CNN still tells its images apart: its image codes over a collected batch.

    The code is the CNN's last ELU (EP's ``DepthOnlyFCBackbone58x87``). Its
    pre-activations can drift far below zero, where the ELU is flat at -1 and passes
    almost no gradient back: every image then gets the same code and the student is
    blind for good. At EP's learning rate (1e-3 for the whole student) two CPU students
    did that, within 400 and 500-1,000 DAgger iterations (``docs/student.md``).

    Args:
        batch: a collected ``(envs, time)`` batch holding the code each step used.
        code_key: that code's entry.

    Returns:
        ``depth_code/spread``: each code channel's standard deviation over the batch's
        steps, averaged over the channels (0: one code for every image);
        ``depth_code/saturated``: the share of code entries at the ELU's floor (< -0.99).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> dead = TensorDict({("next", "depth_code"): -torch.ones(4, 6, 32)}, batch_size=[4, 6])
        >>> depth_code_metrics(dead)
        {'depth_code/spread': 0.0, 'depth_code/saturated': 1.0}
    """
    code = batch.get(code_key).float()
    code = code.reshape(-1, code.shape[-1])
    spread = code.std(0).mean() if code.shape[0] > 1 else code.new_zeros(())
    return {"depth_code/spread": float(spread), "depth_code/saturated": float((code < -0.99).float().mean())}
