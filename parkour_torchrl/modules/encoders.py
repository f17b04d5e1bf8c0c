"""Encoders and estimators around the actor (paper Sec. "Observation and Two-Phase Training"; EP's layouts).

============================  ==========================================  =============
module                        input                                        output
============================  ==========================================  =============
:class:`ScandotsEncoder`      scandots (..., 132)                          (..., 32), Tanh
:class:`PhysicsEncoder`       priv_phys (..., 29)                          (..., 20), ELU
:class:`HistoryEncoder`       proprio history (..., 480) or (..., 10, 48)  (..., 20), ELU
:class:`VelocityEstimator`    proprio (..., 48)                            (..., 3) or (..., 9)
:func:`make_critic_net`       (..., in_features)                           (..., 1)
:class:`DepthBackbone`        depth (..., 1, 58, 87), proprio (..., 48)    (..., 32)
:class:`DepthEncoder`         tensordict (depth, proprio, GRU state)      latent 32, yaw 2
============================  ==========================================  =============

All hidden activations are ELU (EP). Widths come from :mod:`parkour_torchrl.layout`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Unbounded
from torchrl.envs import TensorDictPrimer
from torchrl.modules import MLP, GRUModule
from torchrl.modules.tensordict_module.rnn import recurrent_mode

from parkour_torchrl.layout import (
    DEPTH_KEY,
    DEPTH_PROCESSED_HW,
    HEADING_DIM,
    HISTORY_LEN,
    PERCEPTION_LATENT_DIM,
    PHYS_LATENT_DIM,
    PRIV_PHYS_DIM,
    PRIV_ROBOT_DIM,
    PROPRIO_DIM,
    SCANDOTS_DIM,
)
from parkour_torchrl.modules.cnn_layers import ImageConv2d, MaxPool2x2

__all__ = [
    "ScandotsEncoder",
    "PhysicsEncoder",
    "HistoryEncoder",
    "VelocityEstimator",
    "make_critic_net",
    "DepthBackbone",
    "DepthEncoder",
    "HeldFrameBackbone",
    "ImageConv2d",
    "MaxPool2x2",
    "DEPTH_YAW_SCALE",
]

# EP scales the Tanh yaw head by 1.5 so that it covers |delta_yaw| up to 1.5 rad.
DEPTH_YAW_SCALE: float = 1.5


def _check_width(x: torch.Tensor, width: int, what: str) -> None:
    if x.shape[-1] != width:
        raise ValueError(f"{what}: expected last dim {width}, got input shape {tuple(x.shape)}")


class ScandotsEncoder(nn.Module):
    """Scandots MLP ``132 -> 128 -> 64 -> 32``, ELU between layers, Tanh on the output (EP).

    Args:
        in_features: number of scandots.
        hidden: hidden widths.
        out_features: latent width.

    Examples:
        >>> import torch
        >>> ScandotsEncoder()(torch.randn(5, 132)).shape
        torch.Size([5, 32])
    """

    def __init__(
        self,
        in_features: int = SCANDOTS_DIM,
        hidden: Sequence[int] = (128, 64),
        out_features: int = PERCEPTION_LATENT_DIM,
    ) -> None:
        super().__init__()
        self.in_features = in_features
        self.mlp = MLP(
            in_features=in_features, out_features=out_features, num_cells=list(hidden), activation_class=nn.ELU
        )
        self.mlp.append(nn.Tanh())

    def forward(self, scandots: torch.Tensor) -> torch.Tensor:
        _check_width(scandots, self.in_features, "ScandotsEncoder")
        return self.mlp(scandots)


class PhysicsEncoder(nn.Module):
    """Privileged physics MLP ``29 -> 64 -> 20``, ELU after both layers (EP's priv encoder).

    Args:
        in_features: width of e_phys.
        hidden: hidden widths.
        out_features: latent width.

    Examples:
        >>> import torch
        >>> PhysicsEncoder()(torch.randn(5, 29)).shape
        torch.Size([5, 20])
    """

    def __init__(
        self,
        in_features: int = PRIV_PHYS_DIM,
        hidden: Sequence[int] = (64,),
        out_features: int = PHYS_LATENT_DIM,
    ) -> None:
        super().__init__()
        self.in_features = in_features
        self.mlp = MLP(
            in_features=in_features, out_features=out_features, num_cells=list(hidden), activation_class=nn.ELU
        )
        self.mlp.append(nn.ELU())

    def forward(self, priv_phys: torch.Tensor) -> torch.Tensor:
        _check_width(priv_phys, self.in_features, "PhysicsEncoder")
        return self.mlp(priv_phys)


class HistoryEncoder(nn.Module):
    """Proprio-history encoder for regularised online adaptation (EP's StateHistoryEncoder).

    ``Linear(48, 30)`` per step, then over time ``Conv1d(30, 20, k=4, s=2)``,
    ``Conv1d(20, 10, k=2)``, flatten (10 channels x 3 steps) and ``Linear(30, 20)``;
    ELU after every layer. The layout is fixed for a history of 10 steps (EP).

    Args:
        history_len: number of steps (10).
        step_features: width of one step (48).
        out_features: latent width (20).

    Input ``(..., history_len * step_features)`` (oldest first, as in the actor
    input's history block) or ``(..., history_len, step_features)``.

    Examples:
        >>> import torch
        >>> enc = HistoryEncoder()
        >>> enc(torch.randn(4, 480)).shape, enc(torch.randn(2, 3, 10, 48)).shape
        (torch.Size([4, 20]), torch.Size([2, 3, 20]))
    """

    def __init__(
        self,
        history_len: int = HISTORY_LEN,
        step_features: int = PROPRIO_DIM,
        out_features: int = PHYS_LATENT_DIM,
    ) -> None:
        super().__init__()
        if history_len != 10:
            raise ValueError(f"HistoryEncoder's conv layout is EP's for history_len=10, got {history_len}")
        self.history_len = history_len
        self.step_features = step_features
        channels = 10
        self.step_embed = nn.Sequential(nn.Linear(step_features, 3 * channels), nn.ELU())
        self.temporal = nn.Sequential(
            nn.Conv1d(3 * channels, 2 * channels, kernel_size=4, stride=2),
            nn.ELU(),
            nn.Conv1d(2 * channels, channels, kernel_size=2, stride=1),
            nn.ELU(),
            nn.Flatten(),
        )
        self.out = nn.Sequential(nn.Linear(3 * channels, out_features), nn.ELU())

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        flat_width = self.history_len * self.step_features
        if history.shape[-2:] == (self.history_len, self.step_features):
            lead = history.shape[:-2]
        elif history.shape[-1] == flat_width:
            lead = history.shape[:-1]
        else:
            raise ValueError(
                f"HistoryEncoder: expected (..., {flat_width}) or (..., {self.history_len}, "
                f"{self.step_features}), got {tuple(history.shape)}"
            )
        steps = history.reshape(-1, self.history_len, self.step_features)
        embedded = self.step_embed(steps).transpose(1, 2)  # (N, channels, time) for Conv1d
        return self.out(self.temporal(embedded)).reshape(*lead, -1)


class VelocityEstimator(nn.Module):
    """Base linear velocity from proprio: MLP ``48 -> 128 -> 64 -> 3`` (EP's estimator).

    The target is the first three entries of ``priv_robot`` (the velocity already
    scaled by ``layout.LIN_VEL_SCALE``). With ``pad_to_robot_latent`` the output is
    padded with zeros to the robot latent width (9), ready for the actor input.

    Args:
        in_features: proprio width.
        hidden: hidden widths.
        pad_to_robot_latent: pad the 3 outputs with 6 zeros.

    Examples:
        >>> import torch
        >>> VelocityEstimator()(torch.randn(5, 48)).shape
        torch.Size([5, 3])
        >>> VelocityEstimator(pad_to_robot_latent=True)(torch.randn(5, 48)).shape
        torch.Size([5, 9])
    """

    def __init__(
        self,
        in_features: int = PROPRIO_DIM,
        hidden: Sequence[int] = (128, 64),
        pad_to_robot_latent: bool = False,
    ) -> None:
        super().__init__()
        self.in_features = in_features
        self.pad_to_robot_latent = pad_to_robot_latent
        self.mlp = MLP(in_features=in_features, out_features=3, num_cells=list(hidden), activation_class=nn.ELU)

    def forward(self, proprio: torch.Tensor) -> torch.Tensor:
        _check_width(proprio, self.in_features, "VelocityEstimator")
        velocity = self.mlp(proprio)
        if self.pad_to_robot_latent:
            velocity = nn.functional.pad(velocity, (0, PRIV_ROBOT_DIM - 3))
        return velocity


def make_critic_net(in_features: int, hidden: Sequence[int] = (512, 256, 128)) -> MLP:
    """The critic MLP ``in_features -> 512 -> 256 -> 128 -> 1`` with ELU.

    Args:
        in_features: width of the (noise-free) critic observation.
        hidden: hidden widths.

    Returns:
        A :class:`torchrl.modules.MLP` (concatenates several inputs itself).

    Examples:
        >>> import torch
        >>> make_critic_net(591)(torch.randn(3, 591)).shape
        torch.Size([3, 1])
    """
    if in_features < 1:
        raise ValueError(f"in_features must be positive, got {in_features}")
    return MLP(in_features=in_features, out_features=1, num_cells=list(hidden), activation_class=nn.ELU)


class DepthBackbone(nn.Module):
    """EP's depth CNN plus the proprio combination MLP, one frame to a 32-vector.

    ``Conv2d(1, 32, 5) - MaxPool 2 - ELU - Conv2d(32, 64, 3) - ELU - Linear(64*25*39, 128)
    - ELU - Linear(128, 32) - ELU``, then ``cat(proprio)`` and ``Linear(32 + 48, 128) - ELU
    - Linear(128, 32)``: the GRU input.

    Args:
        proprio_features: width of the proprio input concatenated to the image
            code (48: EP feeds the current proprio; the paper's two past proprio
            vectors would be 96).
        out_features: width of the GRU input.

    Examples:
        >>> import torch
        >>> DepthBackbone()(torch.randn(2, 3, 1, 58, 87), torch.randn(2, 3, 48)).shape
        torch.Size([2, 3, 32])
    """

    def __init__(self, proprio_features: int = PROPRIO_DIM, out_features: int = PERCEPTION_LATENT_DIM) -> None:
        super().__init__()
        height, width = DEPTH_PROCESSED_HW
        self.proprio_features = proprio_features
        conv_h, conv_w = (height - 4) // 2 - 2, (width - 4) // 2 - 2  # 25, 39
        self.image = nn.Sequential(
            ImageConv2d(1, 32, kernel_size=5),
            MaxPool2x2(),
            nn.ELU(),
            nn.Conv2d(32, 64, kernel_size=3),
            nn.ELU(),
            nn.Flatten(),
            nn.Linear(64 * conv_h * conv_w, 128),
            nn.ELU(),
            nn.Linear(128, PERCEPTION_LATENT_DIM),
            nn.ELU(),
        )
        self.combine = nn.Sequential(
            nn.Linear(PERCEPTION_LATENT_DIM + proprio_features, 128), nn.ELU(), nn.Linear(128, out_features)
        )

    def forward(self, depth: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        return self.combine_code(self.encode_image(depth), proprio)

    def encode_image(self, depth: torch.Tensor) -> torch.Tensor:
        """The CNN alone: ``(..., 1, 58, 87)`` images to their ``(..., 32)`` codes (the costly part)."""
        image_shape = (1, *DEPTH_PROCESSED_HW)
        if tuple(depth.shape[-3:]) != image_shape:
            raise ValueError(f"DepthBackbone: expected depth (..., {image_shape}), got {tuple(depth.shape)}")
        lead = depth.shape[:-3]
        return self.image(depth.reshape(-1, 1, *DEPTH_PROCESSED_HW)).reshape(*lead, PERCEPTION_LATENT_DIM)

    def combine_code(self, code: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """An image code with the step's proprio: the GRU input."""
        _check_width(proprio, self.proprio_features, "DepthBackbone proprio")
        return self.combine(torch.cat([code, proprio], dim=-1))


class HeldFrameBackbone(TensorDictModuleBase):
    """:class:`DepthBackbone` whose CNN runs only on the steps that bring a new camera frame.

    Why: the camera captures every ``update_interval`` (5) policy steps and the env holds
    the frame in between, so four steps in five would run the CNN (most of a student
    step's cost) on a frame it has already seen. EP runs its depth encoder only on the
    steps whose ``infos["depth"]`` is new (``on_policy_runner.py``, ``learn_vision``);
    here the image code of the last new frame is held, and the proprio MLP after it
    (and the GRU) still step on every policy step.

    Reads ``depth_key``, ``proprio_key``, ``fresh_key`` (``(..., 1)`` bool: the frame is
    new; :class:`~parkour_torchrl.modules.student.NewFrameTracker` writes it),
    ``"is_init"`` (an episode's first frame is always new) and ``code_key``, the held
    code ``(..., 32)`` (zeros at reset, from the encoder's primer); writes ``out_key``
    (the GRU input) and ``("next", code_key)``, the code this step used.

    Under :func:`~torchrl.modules.set_recurrent_mode` an ``(envs, time)`` segment runs the
    CNN once per new frame (with gradients) and carries each code forward to the steps
    that hold it; the steps before a segment's first new frame hold the code stored at its
    first step (detached, as the GRU state is at a segment's start). Without a
    ``fresh_key`` or a held code in the input, every step's image is encoded (the
    :class:`DepthBackbone` on every step).

    Attributes:
        module: the :class:`DepthBackbone` (its ``forward`` is the every-step path deployment traces).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> backbone = HeldFrameBackbone(DepthBackbone())
        >>> td = TensorDict({"depth": torch.rand(3, 1, 58, 87), ("actor", "proprio"): torch.zeros(3, 48),
        ...                  "depth_fresh": torch.tensor([[True], [False], [False]]),
        ...                  "is_init": torch.zeros(3, 1, dtype=torch.bool), "depth_code": torch.ones(3, 32)}, [3])
        >>> code = backbone(td)["next", "depth_code"]
        >>> bool((code[1:] == 1).all()), bool((code[0] == 1).all())  # held, new
        (True, False)
    """

    def __init__(
        self,
        backbone: DepthBackbone,
        *,
        depth_key: NestedKey = DEPTH_KEY,
        proprio_key: NestedKey = ("actor", "proprio"),
        fresh_key: NestedKey = "depth_fresh",
        code_key: NestedKey = "depth_code",
        out_key: NestedKey = ("_depth_encoder", "gru_input"),
    ) -> None:
        super().__init__()
        self.module = backbone
        self.depth_key, self.proprio_key, self.fresh_key, self.code_key = depth_key, proprio_key, fresh_key, code_key
        self.out_key = out_key
        self.in_keys = [depth_key, proprio_key, fresh_key, "is_init", code_key]
        self.out_keys = [out_key, ("next", code_key)]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        backbone = self.module
        depth, proprio = tensordict.get(self.depth_key), tensordict.get(self.proprio_key)
        fresh, held = tensordict.get(self.fresh_key, None), tensordict.get(self.code_key, None)
        if fresh is None or held is None:
            code = backbone.encode_image(depth)
        else:
            fresh = fresh.reshape(held.shape[:-1])
            is_init = tensordict.get("is_init", None)
            if is_init is not None:
                fresh = fresh | is_init.reshape(fresh.shape)
            if recurrent_mode() and tensordict.ndim >= 2:
                code = self._segment_codes(depth, fresh, held)
            else:
                code = held.clone()
                if bool(fresh.any()):
                    code[fresh] = backbone.encode_image(depth[fresh]).to(code.dtype)
        tensordict.set(self.out_key, backbone.combine_code(code, proprio))
        tensordict.set(("next", self.code_key), code)
        return tensordict

    def _segment_codes(self, depth: torch.Tensor, fresh: torch.Tensor, held: torch.Tensor) -> torch.Tensor:
        # (..., T): slot 0 is the code held at the segment's start, slot t + 1 step t's new code;
        # each step reads the slot of the last new frame at or before it (a running max of the
        # new steps' slots), so gradients reach each new frame's CNN pass from every step holding it
        *lead, steps, width = held.shape
        rows = held.reshape(-1, steps, width)
        flat_fresh = fresh.reshape(-1, steps)
        new = torch.zeros(rows.shape[0] * steps, width, dtype=held.dtype, device=held.device)
        index = flat_fresh.reshape(-1).nonzero().squeeze(-1)
        if index.numel():
            images = depth.reshape(-1, *depth.shape[-3:])[index]
            new = new.index_put((index,), self.module.encode_image(images).to(held.dtype))
        table = torch.cat([rows[:, :1].detach(), new.reshape(-1, steps, width)], dim=1)
        slots = torch.arange(1, steps + 1, device=held.device).expand_as(flat_fresh)
        slot = torch.where(flat_fresh, slots, torch.zeros_like(slots)).cummax(dim=1).values
        code = table.gather(1, slot[..., None].expand(-1, -1, width))
        return code.reshape(*lead, steps, width)


class _LatentYawHead(nn.Module):
    # Linear(512, 34) + Tanh, split into the 32 latent and the 2 yaw values (EP).
    def __init__(self, hidden_size: int) -> None:
        super().__init__()
        self.linear = nn.Linear(hidden_size, PERCEPTION_LATENT_DIM + HEADING_DIM)

    def forward(self, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = torch.tanh(self.linear(hidden))
        return out[..., :PERCEPTION_LATENT_DIM], DEPTH_YAW_SCALE * out[..., PERCEPTION_LATENT_DIM:]


class DepthEncoder(TensorDictSequential):
    """Phase-2 depth encoder: :class:`DepthBackbone`, a GRU (hidden 512), latent and yaw heads.

    A ``TensorDictSequential`` of three modules; the recurrence is TorchRL's
    :class:`~torchrl.modules.GRUModule`, so its state travels in the tensordict:

    - reads ``depth_key`` ``(..., 1, 58, 87)``, ``proprio_key`` ``(..., 48)``,
      ``recurrent_state_key`` ``(..., 1, 512)`` and ``"is_init"`` ``(..., 1)`` (zeroes the
      state where true; add :class:`~torchrl.envs.InitTracker` to the env);
    - writes ``latent_key`` ``(..., 32)`` (Tanh), ``yaw_key`` ``(..., 2)``
      (``1.5 * tanh``, EP) and ``("next", recurrent_state_key)``.

    Add ``encoder.make_tensordict_primer()`` to the env so that the state exists from
    reset (or :func:`torchrl.modules.utils.get_primers_from_module` on a policy holding
    it). Collection runs step by step; to run over ``(batch, time)`` sequences in a loss
    use ``with torchrl.modules.set_recurrent_mode(True):`` (the state read at the first
    step of each sequence, resets inside handled from ``is_init``).

    Args:
        depth_key: processed depth image key (the depth transforms process
            ``layout.DEPTH_KEY`` in place).
        proprio_key: proprio key (flat noisy 48-vector; the teacher pipeline writes
            it at ``("actor", "proprio")``).
        latent_key: output key of the 32 latent.
        yaw_key: output key of the 2 yaw estimates.
        recurrent_state_key: key of the GRU state.
        hidden_size: GRU hidden size (512).
        proprio_features: width of the proprio input.
        fresh_key: where the env says a step's frame is new (``(..., 1)`` bool); given
            with ``code_key``, the CNN runs on new frames only and the code of the last one
            is held in between (:class:`HeldFrameBackbone`); ``None``: the CNN on every step.
        code_key: the held image code's state key (with ``fresh_key``; in the primer).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> enc = DepthEncoder()
        >>> td = TensorDict({
        ...     "depth": torch.zeros(4, 1, 58, 87),
        ...     ("actor", "proprio"): torch.zeros(4, 48),
        ...     "is_init": torch.ones(4, 1, dtype=torch.bool),
        ... }, batch_size=[4])
        >>> td = enc(td)
        >>> td["depth_latent"].shape, td["yaw_estimate"].shape, td["next", "depth_gru_state"].shape
        (torch.Size([4, 32]), torch.Size([4, 2]), torch.Size([4, 1, 512]))
    """

    def __init__(
        self,
        depth_key: NestedKey = DEPTH_KEY,
        proprio_key: NestedKey = ("actor", "proprio"),
        latent_key: NestedKey = "depth_latent",
        yaw_key: NestedKey = "yaw_estimate",
        recurrent_state_key: NestedKey = "depth_gru_state",
        hidden_size: int = 512,
        proprio_features: int = PROPRIO_DIM,
        fresh_key: NestedKey | None = None,
        code_key: NestedKey | None = None,
    ) -> None:
        if (fresh_key is None) != (code_key is None):
            raise ValueError(f"give both fresh_key and code_key or neither, got {fresh_key!r} and {code_key!r}")
        gru_input_key = ("_depth_encoder", "gru_input")
        gru_output_key = ("_depth_encoder", "gru_output")
        if fresh_key is None:
            backbone = TensorDictModule(
                DepthBackbone(proprio_features=proprio_features),
                in_keys=[depth_key, proprio_key],
                out_keys=[gru_input_key],
            )
        else:
            backbone = HeldFrameBackbone(DepthBackbone(proprio_features=proprio_features), depth_key=depth_key,
                                         proprio_key=proprio_key, fresh_key=fresh_key, code_key=code_key,
                                         out_key=gru_input_key)
        gru = GRUModule(
            input_size=PERCEPTION_LATENT_DIM,
            hidden_size=hidden_size,
            in_keys=[gru_input_key, recurrent_state_key, "is_init"],
            out_keys=[gru_output_key, ("next", recurrent_state_key)],
        )
        head = TensorDictModule(_LatentYawHead(hidden_size), in_keys=[gru_output_key], out_keys=[latent_key, yaw_key])
        selected = [latent_key, yaw_key, ("next", recurrent_state_key)]
        if code_key is not None:
            selected.append(("next", code_key))
        super().__init__(backbone, gru, head, selected_out_keys=selected)
        self.gru_module = gru
        self.code_key = code_key

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """The :class:`~torchrl.envs.TensorDictPrimer` that adds the zero GRU state (and held image code) at reset."""
        primer = self.gru_module.make_tensordict_primer()
        if self.code_key is None:
            return primer
        specs = dict(primer.primers.items(include_nested=True, leaves_only=True))
        specs[self.code_key] = Unbounded(shape=(PERCEPTION_LATENT_DIM,))
        return TensorDictPrimer(specs, expand_specs=True)
