"""The deployable policies: plain tensor-in, tensor-out modules over a trained model's own networks.

A trained :class:`~parkour_torchrl.modules.student.StudentModel` or
:class:`~parkour_torchrl.modules.teacher.TeacherModel` reads and writes TensorDict
entries; the robot side has tensors. :class:`StudentDeployPolicy` and
:class:`TeacherDeployPolicy` are the same networks (the model's own modules, not
copies) wired in the layout order of :data:`parkour_torchrl.layout.ACTOR_INPUT_LAYOUT`
with tensor arguments, which is what TorchScript, ``torch.export`` and ONNX take:

- student: ``(proprio (B, 48), proprio_history (B, 480), depth (B, 1, 58, 87),
  depth_gru_state (B, 1, 512)) -> (joint_target (B, 12), action (B, 12), yaw (B, 2),
  next_depth_gru_state (B, 1, 512))``; the heading is its own yaw estimate everywhere (no
  oracle on the robot: :meth:`StudentModel.deploy`); a fresh episode starts from a
  zero state (what ``is_init`` does in the TensorDict policy);
- teacher: ``(proprio, proprio_history, heading (B, 2), scandots (B, 132), priv_phys
  (B, 29), priv_robot (B, 9)) -> (joint_target, action)``; its last four inputs are
  privileged (a simulator has them, a robot does not).

``action`` is the policy's mean clipped to +-:data:`go2.ACTION_CLIP`, as the env
clips it (the next proprio vector's ``last_action``); ``joint_target`` is
``q_default + ACTION_SCALE * action``, then clipped to the targets whose PD torque at
the measured joint state (read from ``proprio``) stays within the Go2's torque limits
(:func:`torque_limited_targets`), so that a motor driver that does not clip (or clips
differently) receives what the env's actuators apply.

The MoE layer keeps its conditional compute: :class:`TopKExperts` evaluates only the
``top_k`` selected experts of each row, by gathering their weights (no data-dependent
shapes, so it traces and exports), with the gating of
:meth:`~parkour_torchrl.modules.moe.SparseMoE.route` itself.
"""

from __future__ import annotations

import torch
from torch import nn

from parkour_torchrl import layout
from parkour_torchrl.modules.actors import MoEActorNet
from parkour_torchrl.modules.moe import SparseMoE
from parkour_torchrl.robots import go2

__all__ = [
    "STUDENT_INPUTS",
    "STUDENT_OUTPUTS",
    "TEACHER_INPUTS",
    "TEACHER_OUTPUTS",
    "StudentDeployPolicy",
    "TeacherDeployPolicy",
    "TopKExperts",
    "torque_limited_targets",
]

#: (name, shape without the batch) of each input and output, in argument order; the GRU
#: state is (layers, hidden), TorchRL's GRUModule convention, for the default hidden size
#: (an artifact's metadata holds its model's own shapes).
STUDENT_INPUTS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("proprio", (layout.PROPRIO_DIM,)),
    ("proprio_history", (layout.HISTORY_LEN * layout.PROPRIO_DIM,)),
    ("depth", (1, *layout.DEPTH_PROCESSED_HW)),
    ("depth_gru_state", (1, 512)),
)
STUDENT_OUTPUTS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("joint_target", (go2.NUM_JOINTS,)),
    ("action", (layout.ACTION_DIM,)),
    ("yaw", (layout.HEADING_DIM,)),
    ("next_depth_gru_state", (1, 512)),
)
TEACHER_INPUTS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("proprio", (layout.PROPRIO_DIM,)),
    ("proprio_history", (layout.HISTORY_LEN * layout.PROPRIO_DIM,)),
    ("heading", (layout.HEADING_DIM,)),
    ("scandots", (layout.SCANDOTS_DIM,)),
    ("priv_phys", (layout.PRIV_PHYS_DIM,)),
    ("priv_robot", (layout.PRIV_ROBOT_DIM,)),
)
TEACHER_OUTPUTS: tuple[tuple[str, tuple[int, ...]], ...] = STUDENT_OUTPUTS[:2]


class _TorqueLimits(nn.Module):
    # The Go2's figures as buffers, so that they travel inside an exported artifact.
    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("default_joint_pos", torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float32))
        self.register_buffer("torque_limit", torch.tensor(go2.TORQUE_LIMIT_VEC, dtype=torch.float32))

    def forward(self, mean_action: torch.Tensor, proprio: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return torque_limited_targets(mean_action, proprio, self.default_joint_pos, self.torque_limit)


def torque_limited_targets(
    mean_action: torch.Tensor,
    proprio: torch.Tensor,
    default_joint_pos: torch.Tensor | None = None,
    torque_limit: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The env's action clip and PD targets, with the targets clipped to the torque limits.

    ``action = clip(mean_action, +-ACTION_CLIP)`` and ``target = q_default +
    ACTION_SCALE * action`` (the env's ``_step``); then ``target`` is clipped to
    ``q + (Kd * qdot +- tau_max) / Kp``, the targets whose PD torque ``Kp * (target -
    q) - Kd * qdot`` at the measured ``q``, ``qdot`` (the proprio vector's
    ``joint_pos`` and ``joint_vel``, unscaled) lies within ``+-tau_max``: the torque the
    env's actuators apply at the first substep (they clip the torque itself, at every
    substep), as robot deploy code clips targets for a motor driver that takes targets
    and gains (robot parkour's ``a1_real.py``, ``computer_clip_torque``).

    Args:
        mean_action: (..., 12) the policy's action.
        proprio: (..., 48) the proprio vector it was computed from.
        default_joint_pos: (12,) default pose (``go2.DEFAULT_JOINT_POS_VEC``).
        torque_limit: (12,) torque limits (``go2.TORQUE_LIMIT_VEC``).

    Returns:
        ``(joint_target, action)``, each (..., 12).

    Examples:
        >>> import torch
        >>> proprio = torch.zeros(1, 48)  # at the default pose, at rest
        >>> target, action = torque_limited_targets(torch.full((1, 12), 9.0), proprio)
        >>> action[0, 0].item(), round((target - torch.tensor(go2.DEFAULT_JOINT_POS_VEC))[0, 0].item() * go2.KP, 4)
        (4.800000190734863, 23.7)
    """
    if default_joint_pos is None:
        default_joint_pos = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=mean_action.dtype, device=mean_action.device)
    if torque_limit is None:
        torque_limit = torch.tensor(go2.TORQUE_LIMIT_VEC, dtype=mean_action.dtype, device=mean_action.device)
    action = mean_action.clamp(-go2.ACTION_CLIP, go2.ACTION_CLIP)
    target = default_joint_pos + go2.ACTION_SCALE * action
    q = default_joint_pos + proprio[..., layout.proprio_slice("joint_pos")] / layout.PROPRIO_SCALES["joint_pos"]
    qdot = proprio[..., layout.proprio_slice("joint_vel")] / layout.PROPRIO_SCALES["joint_vel"]
    low = q + (go2.KD * qdot - torque_limit) / go2.KP
    high = q + (go2.KD * qdot + torque_limit) / go2.KP
    # maximum/minimum rather than clamp with tensor bounds: every exporter takes them
    return torch.minimum(torch.maximum(target, low), high), action


class TopKExperts(nn.Module):
    """A :class:`SparseMoE` in eval mode that evaluates only each row's ``top_k`` experts, traceably.

    The gating is :meth:`SparseMoE.route` (no noise: eval); each row then gathers the
    weights and biases of its ``top_k`` experts and multiplies by those alone, so the
    expert FLOPs are ``top_k / num_experts`` of a dense layer's, with shapes that do not
    depend on the routing: it traces (TorchScript), exports (``torch.export``) and
    converts (ONNX), where the training layer's per-expert blocks (sized by a host read
    of the routing) do not. For one row (the robot's batch) the gather reads
    ``top_k`` weight matrices; for large batches the training layer's dispatch is
    cheaper. Shares ``moe``'s parameters.

    Examples:
        >>> import torch
        >>> moe = SparseMoE(8, 6, num_experts=4, top_k=2).eval()
        >>> _ = torch.nn.init.normal_(moe.w_gate)  # a trained router, not the zero one
        >>> x = torch.randn(5, 8)
        >>> torch.allclose(TopKExperts(moe)(x), moe(x)[0], atol=1e-6)
        True
    """

    def __init__(self, moe: SparseMoE) -> None:
        super().__init__()
        self.moe = moe

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        moe = self.moe
        top_gates, top_experts, _, _ = moe.route(x.reshape(-1, moe.in_features))
        weight = moe.weight[top_experts]  # (rows, k, in, out): the selected experts only
        bias = moe.bias[top_experts]  # (rows, k, out)
        rows = x.reshape(-1, 1, 1, moe.in_features)
        expert_out = torch.matmul(rows, weight).squeeze(-2) + bias  # (rows, k, out)
        y = (top_gates.unsqueeze(-1) * expert_out).sum(-2)
        return y.reshape(*x.shape[:-1], moe.out_features)


class _ActorMean(nn.Module):
    # The actor network's mean action as one tensor: an MLP as it is, the MoE actor
    # through TopKExperts (its routing data is for training only).
    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net
        self.top_k = TopKExperts(net.moe) if isinstance(net, MoEActorNet) else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.top_k is None:
            return self.net(x)
        return self.net.post(self.top_k(self.net.pre(x)))


def _actor_net(actor: nn.Module) -> nn.Module:
    # MoEActor keeps its network at .net, a TensorDictModule at .module
    return actor.net if hasattr(actor, "net") else actor.module


class StudentDeployPolicy(nn.Module):
    """The depth student as a tensor module: one 50 Hz step of the robot's policy.

    Args:
        student: a trained :class:`~parkour_torchrl.modules.student.StudentModel`; its
            modules are shared, not copied (put it in eval mode for deployment).

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules.student import StudentModel
        >>> from parkour_torchrl.modules.teacher import TeacherModel
        >>> policy = StudentDeployPolicy(StudentModel(TeacherModel("mlp_small")).eval())
        >>> inputs = policy.example_inputs(batch_size=2)
        >>> [tuple(t.shape) for t in policy(*inputs)]
        [(2, 12), (2, 12), (2, 2), (2, 1, 512)]
    """

    input_names = tuple(name for name, _ in STUDENT_INPUTS)
    output_names = tuple(name for name, _ in STUDENT_OUTPUTS)

    def __init__(self, student: nn.Module) -> None:
        super().__init__()
        encoder = student.depth_encoder
        self.backbone = encoder[0].module
        self.gru = encoder.gru_module.gru  # nn.GRU, batch_first
        self.head = encoder[2].module
        self.history_encoder = student.history_encoder.module
        self.velocity_estimator = student.velocity_estimator.module  # padded to the robot latent
        self.actor = _ActorMean(_actor_net(student.actor))
        self.limits = _TorqueLimits()
        self.hidden_size = int(self.gru.hidden_size)

    def example_inputs(self, batch_size: int = 1) -> tuple[torch.Tensor, ...]:
        """Random inputs of the right shapes (a zero GRU state), for tracing and tests."""
        generator = torch.Generator().manual_seed(0)
        proprio = torch.randn(batch_size, layout.PROPRIO_DIM, generator=generator)
        history = torch.randn(batch_size, layout.HISTORY_LEN * layout.PROPRIO_DIM, generator=generator)
        depth = torch.rand(batch_size, 1, *layout.DEPTH_PROCESSED_HW, generator=generator) - 0.5
        return proprio, history, depth, torch.zeros(batch_size, 1, self.hidden_size)

    def forward(self, proprio: torch.Tensor, proprio_history: torch.Tensor, depth: torch.Tensor,
                depth_gru_state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        gru_input = self.backbone(depth, proprio)
        # the history as (batch, steps, features): HistoryEncoder's flat-input check
        # compares the batch size with the history length, which torch.export would guard on
        steps = proprio_history.reshape(-1, layout.HISTORY_LEN, layout.PROPRIO_DIM)
        # GRUModule's state is (batch, layers, hidden); nn.GRU's is (layers, batch, hidden)
        gru_out, hidden = self.gru(gru_input.unsqueeze(1), depth_gru_state.transpose(0, 1).contiguous())
        latent, yaw = self.head(gru_out[:, 0])
        actor_input = torch.cat(
            (proprio, yaw, latent, self.history_encoder(steps), self.velocity_estimator(proprio), proprio_history),
            dim=-1)  # layout.ACTOR_INPUT_LAYOUT order, the estimated yaw as the heading
        joint_target, action = self.limits(self.actor(actor_input), proprio)
        return joint_target, action, yaw, hidden.transpose(0, 1)


class TeacherDeployPolicy(nn.Module):
    """The privileged teacher's mean action as a tensor module (for sim-to-sim checks; a robot lacks its inputs).

    Args:
        teacher: a trained :class:`~parkour_torchrl.modules.teacher.TeacherModel`;
            its modules are shared, not copied.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules.teacher import TeacherModel
        >>> policy = TeacherDeployPolicy(TeacherModel("mlp_small").eval())
        >>> [tuple(t.shape) for t in policy(*policy.example_inputs(3))]
        [(3, 12), (3, 12)]
    """

    input_names = tuple(name for name, _ in TEACHER_INPUTS)
    output_names = tuple(name for name, _ in TEACHER_OUTPUTS)

    def __init__(self, teacher: nn.Module) -> None:
        super().__init__()
        self.scandots_encoder = teacher.policy[0].module
        self.physics_encoder = teacher.physics_encoder.module
        self.actor = _ActorMean(_actor_net(teacher.actor))
        self.limits = _TorqueLimits()

    def example_inputs(self, batch_size: int = 1) -> tuple[torch.Tensor, ...]:
        """Random inputs of the right shapes, for tracing and tests."""
        generator = torch.Generator().manual_seed(0)
        return tuple(torch.randn(batch_size, *shape, generator=generator) for _, shape in TEACHER_INPUTS)

    def forward(self, proprio: torch.Tensor, proprio_history: torch.Tensor, heading: torch.Tensor,
                scandots: torch.Tensor, priv_phys: torch.Tensor,
                priv_robot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        actor_input = torch.cat((proprio, heading, self.scandots_encoder(scandots), self.physics_encoder(priv_phys),
                                 priv_robot, proprio_history), dim=-1)  # layout.ACTOR_INPUT_LAYOUT order
        return self.limits(self.actor(actor_input), proprio)
