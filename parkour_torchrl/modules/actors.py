"""The actor zoo of paper Table I: the MoE actor and four sequential MLP baselines.

Layouts (input 591, output 12, ELU between layers; paper Sec. "Mixture of Experts" and
Table I, the widths those of Table I's parameter counts with a 591 input):

================  ============================================================  =============
name              hidden layers                                                 total/active
================  ============================================================  =============
``moe``           Linear 512, Linear 256, MoE 256->256 (top 4 of 16), Linear 256  1.56M / 0.77M
``mlp_small``     256, 128, 64                                                  0.19M
``mlp_medium``    512, 256, 128                                                 0.47M
``mlp_large``     512, 512, 387                                                 0.77M
``mlp_xl``        1024, 620, 512                                                1.57M
================  ============================================================  =============

Each count rounds to the figure of Table I at one decimal of a million.

The zoo is a convenience, not a limit: :class:`~parkour_torchrl.modules.TeacherModel`
takes any network from the actor input to the action mean (``TeacherModel(my_net)``),
and an actor's auxiliary losses reach the losses through the interface of
:mod:`parkour_torchrl.modules.auxiliary` (``examples/custom_actor.py``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP

from parkour_torchrl._attributes import set_attribute
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.layout import ACTION_DIM, ACTOR_INPUT_DIM
from parkour_torchrl.modules.input_grad import limit_input_gradient
from parkour_torchrl.modules.moe import SparseMoE
from parkour_torchrl.modules.moe_module import SparseMoEModule

__all__ = [
    "ACTOR_NAMES",
    "MLP_HIDDEN",
    "MOE_GATES_KEY",
    "MOE_AUX_LOSS_KEY",
    "MOE_NOISE_KEY",
    "MoEActorNet",
    "MoEActor",
    "PAPER_MOE_HIDDEN",
    "moe_widths",
    "make_actor_net",
    "make_actor",
    "count_parameters",
    "replay_routing_noise",
]

MLP_HIDDEN: dict[str, tuple[int, ...]] = {
    "mlp_small": (256, 128, 64),
    "mlp_medium": (512, 256, 128),
    "mlp_large": (512, 512, 387),
    "mlp_xl": (1024, 620, 512),
}
ACTOR_NAMES: tuple[str, ...] = ("moe", *MLP_HIDDEN)

MOE_GATES_KEY: tuple[str, str] = ("moe", "gates")
MOE_AUX_LOSS_KEY: tuple[str, str] = ("moe", "aux_loss")
MOE_NOISE_KEY: tuple[str, str] = ("moe", "noise")

_MOE_KWARGS = (
    "num_experts",
    "top_k",
    "noisy_gating",
    "noise_activation",
    "importance_weight",
    "load_weight",
    "noise_epsilon",
)


PAPER_MOE_HIDDEN: tuple[int, ...] = (512, 256)
PAPER_MOE_POST_HIDDEN: int = 256
_MIN_MOE_WIDTH = 32


def moe_widths(in_features: int, out_features: int) -> tuple[tuple[int, ...], int]:
    """The default ``(hidden, post_hidden)`` of the MoE actor for a task's widths.

    The paper's ``(512, 256)`` and ``256``, each capped at ``4 * max(in_features,
    out_features)`` rounded up to a power of two (at least 32): the paper's 591 -> 12
    actor keeps its widths, a small task gets a small network (6 -> 2: 32, 32, 32)
    instead of the paper's 1.26M parameters.

    Examples:
        >>> moe_widths(591, 12)
        ((512, 256), 256)
        >>> moe_widths(6, 2)
        ((32, 32), 32)
    """
    cap = max(_MIN_MOE_WIDTH, 1 << max(0, 4 * max(int(in_features), int(out_features)) - 1).bit_length())
    return tuple(min(w, cap) for w in PAPER_MOE_HIDDEN), min(PAPER_MOE_POST_HIDDEN, cap)


class MoEActorNet(nn.Module):
    """The paper's MoE actor: ``Linear 512 - Linear 256 - SparseMoE 256->256 - Linear 256 - out``.

    ELU after every hidden layer (the MoE's output included); the last layer is linear.

    Args:
        in_features: actor input width (591).
        out_features: action width (12).
        hidden: widths of the dense layers before the MoE; the last is the MoE's width
            (in and out). ``None``: the paper's ``(512, 256)`` for the paper's widths,
            smaller for a small task (:func:`moe_widths`).
        post_hidden: width of the dense layer after the MoE; ``None``: as ``hidden``.
        **moe_kwargs: forwarded to :class:`SparseMoE` (``num_experts``, ``top_k``,
            ``noisy_gating``, ``noise_activation``, ``importance_weight``,
            ``load_weight``, ``noise_epsilon``).

    ``forward(x, noise=None)`` returns ``(loc, gates, aux_loss, noise)``; see
    :meth:`SparseMoE.forward` (``noise`` is the routing noise used, zeros when none).

    Examples:
        >>> import torch
        >>> net = MoEActorNet()
        >>> loc, gates, aux_loss, noise = net(torch.randn(3, 591))
        >>> loc.shape, gates.shape, noise.shape
        (torch.Size([3, 12]), torch.Size([3, 16]), torch.Size([3, 16]))
        >>> MoEActorNet(6, 2).moe.in_features, MoEActorNet(6, 2, hidden=(64,)).moe.in_features
        (32, 64)
    """

    def __init__(
        self,
        in_features: int = ACTOR_INPUT_DIM,
        out_features: int = ACTION_DIM,
        hidden: Sequence[int] | None = None,
        post_hidden: int | None = None,
        **moe_kwargs,
    ) -> None:
        super().__init__()
        unknown = set(moe_kwargs) - set(_MOE_KWARGS)
        if unknown:
            raise ConfigError(f"unknown MoE arguments {sorted(unknown)}; allowed: {_MOE_KWARGS}")
        default_hidden, default_post = moe_widths(in_features, out_features)
        hidden = default_hidden if hidden is None else tuple(hidden)
        post_hidden = default_post if post_hidden is None else post_hidden
        if not hidden:
            raise ValueError("hidden must name at least one layer width before the MoE")
        self.in_features = in_features
        self.pre = MLP(
            in_features=in_features,
            out_features=hidden[-1],
            num_cells=list(hidden[:-1]),
            activation_class=nn.ELU,
        )
        self.pre.append(nn.ELU())
        width = hidden[-1]
        self.moe = SparseMoE(width, width, **moe_kwargs)
        self.post = nn.Sequential(
            nn.ELU(), nn.Linear(width, post_hidden), nn.ELU(), nn.Linear(post_hidden, out_features)
        )

    def forward(
        self, x: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        if x.shape[-1] != self.in_features:
            raise ValueError(f"input width {x.shape[-1]} does not match in_features={self.in_features}")
        hidden, gates, aux_loss, used_noise = self.moe(self.pre(x), noise=noise, return_noise=True)
        return self.post(hidden), gates, aux_loss, used_noise


def make_actor_net(
    name: str,
    in_features: int = ACTOR_INPUT_DIM,
    out_features: int = ACTION_DIM,
    input_grad_columns: slice | None = None,
    hidden: Sequence[int] | None = None,
    **moe_kwargs,
) -> nn.Module:
    """Build one actor of the zoo as a plain ``nn.Module``.

    Args:
        name: one of :data:`ACTOR_NAMES`.
        in_features: input width.
        out_features: output width.
        input_grad_columns: the input columns that come from trained modules (the
            teacher's encoder latents): the first layer computes the input gradient
            of these only (:class:`~parkour_torchrl.modules.input_grad.InputColumnsGradLinear`);
            ``None``: of every column, as ``nn.Linear``.
        hidden: the hidden widths. For an MLP its layers (default :data:`MLP_HIDDEN`);
            for ``"moe"`` the dense layers before the MoE, the last being the MoE's
            width (default :func:`moe_widths`: the paper's for the paper's widths,
            smaller for a small task).
        **moe_kwargs: only for ``"moe"``: ``post_hidden`` and the :class:`SparseMoE`
            arguments, so that a Hydra ``model`` config can be splatted
            (``make_actor_net(**cfg.model)``). The MLPs accept none (a ValueError names
            any given), so that a MoE setting never silently does nothing.

    Returns:
        For ``"moe"`` a :class:`MoEActorNet` (tensor in; ``(loc, gates, aux_loss,
        noise)`` out); for the MLPs a :class:`torchrl.modules.MLP` (tensor in, tensor
        out).

    Examples:
        >>> import torch
        >>> net = make_actor_net("mlp_large")
        >>> net(torch.randn(2, 591)).shape
        torch.Size([2, 12])
        >>> moe = make_actor_net("moe", top_k=2)
        >>> moe(torch.randn(2, 591))[0].shape
        torch.Size([2, 12])
        >>> count_parameters(make_actor_net("moe", in_features=6, out_features=2))[0]
        20322
    """
    if name == "moe":
        net = MoEActorNet(in_features, out_features, hidden=hidden, **moe_kwargs)
    elif name in MLP_HIDDEN:
        if moe_kwargs:
            raise ConfigError(
                f"actor {name!r} is an MLP and takes no MoE arguments, got {sorted(moe_kwargs)}"
            )
        net = MLP(
            in_features=in_features,
            out_features=out_features,
            num_cells=list(MLP_HIDDEN[name] if hidden is None else hidden),
            activation_class=nn.ELU,
        )
    else:
        raise ConfigError(f"unknown actor name {name!r}; expected one of {ACTOR_NAMES}")
    return net if input_grad_columns is None else limit_input_gradient(net, input_grad_columns)


def count_parameters(net: nn.Module) -> tuple[int, int]:
    """Total parameters and those active for one input (the MoE's top-k experts only).

    Args:
        net: any module; every :class:`SparseMoE` inside it counts its gating
            matrices and ``top_k`` of its experts as active.

    Returns:
        ``(total, active)``.

    Examples:
        >>> total, active = count_parameters(make_actor_net("moe"))
        >>> round(total / 1e6, 1), round(active / 1e6, 1)
        (1.6, 0.8)
    """
    total = sum(p.numel() for p in net.parameters())
    inactive = 0
    for module in net.modules():
        if isinstance(module, SparseMoE):
            moe_total = sum(p.numel() for p in module.parameters(recurse=False))
            inactive += moe_total - module.active_parameters
    return total, total - inactive


class MoEActor(TensorDictModuleBase):
    """TensorDict wrapper of :class:`MoEActorNet` that also writes the routing data.

    Reads ``in_keys`` (concatenated along the last dim, in order) and writes, with
    ``prefix="moe"`` (the default):

    - ``out_keys[0]`` (default ``"loc"``): the action mean ``(*batch, out_features)``;
    - ``("moe", "gates")``: dense gates ``(*batch, num_experts)``, ``top_k`` non-zeros
      per row summing to one;
    - ``("moe", "aux_loss")``: the MoE auxiliary loss of this call (one scalar over the
      whole batch), broadcast to shape ``(*batch,)`` so that it fits the tensordict;
      every entry holds the same value, so ``.mean()`` recovers the scalar (and its
      gradient);
    - ``("moe", "noise")``: the routing noise ``eps`` actually used
      ``(*batch, num_experts)``: a fresh N(0, 1) sample per call in training mode,
      zeros in eval mode or without noisy gating. Call ``.eval()`` for a deterministic
      evaluation: TorchRL's ``ExplorationType.DETERMINISTIC`` picks the Gaussian's mean
      but leaves the routing noise on in training mode (see :class:`SparseMoE`).

    It declares its auxiliary loss and its recorded noise through the interface of
    :mod:`parkour_torchrl.modules.auxiliary` (``aux_loss_keys = {"moe_aux": ("moe",
    "aux_loss")}``, ``replay_keys = [("moe", "noise")]``), which is how the PPO and
    DAgger losses find them. Another ``prefix`` moves the three entries under it and
    names the loss ``f"{prefix}_aux"``, so that two MoE actors in one pipeline keep
    their losses apart.

    Replay: with :attr:`replay_noise` set (see :func:`replay_routing_noise`) the module
    reads ``("moe", "noise")`` from the input instead of drawing, so that a PPO loss
    recomputes the gates and log-probabilities of collection exactly. It is off by
    default on purpose: TorchRL's ``step_mdp`` can carry root keys from one step to
    the next, so "the key is present" must not mean "reuse it". The noise key is not
    part of :attr:`in_keys` (the collector must not need it); in replay mode it is
    read in addition.

    Args:
        net: the :class:`MoEActorNet`.
        in_keys: keys of the actor input pieces.
        out_keys: one key, for the action mean.

    Keyword Args:
        prefix: the root of the gate, aux-loss and noise entries and the loss name.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> actor = make_actor("moe")
        >>> td = TensorDict({"actor_input": torch.randn(4, 591)}, batch_size=[4])
        >>> td = actor(td)
        >>> td["loc"].shape, td["moe", "gates"].shape, td["moe", "aux_loss"].shape
        (torch.Size([4, 12]), torch.Size([4, 16]), torch.Size([4]))
        >>> with replay_routing_noise(actor):
        ...     replayed = actor(td.exclude("loc").clone())
        >>> torch.equal(replayed["loc"], td["loc"])
        True
    """

    def __init__(
        self,
        net: MoEActorNet,
        in_keys: Sequence[NestedKey] = ("actor_input",),
        out_keys: Sequence[NestedKey] = ("loc",),
        *,
        prefix: str = "moe",
    ) -> None:
        super().__init__()
        in_keys = list(in_keys)
        out_keys = list(out_keys)
        if not in_keys:
            raise ValueError("in_keys must name at least one key")
        if len(out_keys) != 1:
            raise ValueError(f"out_keys must be one key (the action mean), got {out_keys}")
        if not isinstance(prefix, str) or not prefix:
            raise ValueError(f"prefix must be a non-empty string, got {prefix!r}")
        self.net = net
        self.prefix = prefix
        self.gates_key, self.aux_loss_key, self.noise_key = (prefix, "gates"), (prefix, "aux_loss"), (prefix, "noise")
        self.in_keys = in_keys
        self.out_keys = [*out_keys, self.gates_key, self.aux_loss_key, self.noise_key]
        self.replay_noise = False
        # The interface of parkour_torchrl.modules.auxiliary, read by the losses.
        self.aux_loss_keys: dict[str, NestedKey] = {f"{prefix}_aux": self.aux_loss_key}
        self.replay_keys: list[NestedKey] = [self.noise_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pieces = [tensordict.get(key) for key in self.in_keys]
        x = pieces[0] if len(pieces) == 1 else torch.cat(pieces, dim=-1)
        noise = None
        if self.replay_noise:
            if self.noise_key not in tensordict.keys(include_nested=True):
                raise ValueError(
                    f"replay_noise is on but the input has no {self.noise_key} entry to replay"
                )
            if self.net.moe.noisy_gating:
                noise = tensordict.get(self.noise_key)
        loc, gates, aux_loss, used_noise = self.net(x, noise=noise)
        batch_shape = x.shape[:-1]
        tensordict.set(self.out_keys[0], loc)
        tensordict.set(self.gates_key, gates)
        tensordict.set(self.aux_loss_key, aux_loss.expand(batch_shape))
        tensordict.set(self.noise_key, used_noise)
        return tensordict


@contextlib.contextmanager
def replay_routing_noise(module: nn.Module, enabled: bool = True) -> Iterator[nn.Module]:
    """Within the block, every :class:`MoEActor` (and :class:`SparseMoEModule`) inside ``module`` replays the recorded noise.

    Args:
        module: a :class:`MoEActor` or anything containing one (a ProbabilisticActor,
            a loss module).
        enabled: the flag to set within the block.

    Yields:
        ``module``.

    Raises:
        ValueError: if ``module`` contains no :class:`MoEActor`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> actor = make_actor("moe")
        >>> td = actor(TensorDict({"actor_input": torch.randn(2, 591)}, batch_size=[2]))
        >>> with replay_routing_noise(actor):
        ...     again = actor(td.clone())
        >>> torch.equal(again["moe", "gates"], td["moe", "gates"])
        True
    """
    actors = [m for m in module.modules() if isinstance(m, (MoEActor, SparseMoEModule))]
    if not actors:
        raise ValueError(f"{type(module).__name__} contains no MoEActor or SparseMoEModule whose noise could be replayed")
    with set_attribute(actors, "replay_noise", enabled):
        yield module


def make_actor(
    name: str,
    in_keys: Sequence[NestedKey] = ("actor_input",),
    out_keys: Sequence[NestedKey] = ("loc",),
    in_features: int = ACTOR_INPUT_DIM,
    out_features: int = ACTION_DIM,
    input_grad_columns: slice | None = None,
    hidden: Sequence[int] | None = None,
    prefix: str = "moe",
    **moe_kwargs,
) -> TensorDictModuleBase:
    """Build an actor of the zoo as a TensorDict module writing the action mean.

    Args:
        name: one of :data:`ACTOR_NAMES`.
        in_keys: keys read and concatenated in order along the last dim.
        out_keys: one key, for the action mean.
        in_features: total width of the concatenated input.
        out_features: action width.
        input_grad_columns: as for :func:`make_actor_net`.
        hidden: the hidden widths, as for :func:`make_actor_net` (``None``: the zoo's,
            the MoE's sized to the task by :func:`moe_widths`).
        prefix: ``"moe"`` only: the root of the MoE's entries (:class:`MoEActor`).
        **moe_kwargs: as for :func:`make_actor_net` (``"moe"`` only).

    Returns:
        For ``"moe"`` a :class:`MoEActor` (also writes ``(prefix, "gates")``,
        ``(prefix, "aux_loss")``, ``(prefix, "noise")``); for the MLPs a
        ``TensorDictModule`` over a :class:`torchrl.modules.MLP` (which concatenates
        its inputs itself) writing only ``out_keys``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> actor = make_actor("mlp_small", in_keys=["a", "b"], in_features=10)
        >>> td = actor(TensorDict({"a": torch.randn(3, 4), "b": torch.randn(3, 6)}, [3]))
        >>> td["loc"].shape
        torch.Size([3, 12])
    """
    out_keys = list(out_keys)
    if len(out_keys) != 1:
        raise ValueError(f"out_keys must be one key (the action mean), got {out_keys}")
    net = make_actor_net(name, in_features=in_features, out_features=out_features,
                         input_grad_columns=input_grad_columns, hidden=hidden, **moe_kwargs)
    if isinstance(net, MoEActorNet):
        return MoEActor(net, in_keys=in_keys, out_keys=out_keys, prefix=prefix)
    if prefix != "moe":
        raise ConfigError(f"prefix applies to the 'moe' actor only, got prefix={prefix!r} for {name!r}")
    return TensorDictModule(net, in_keys=list(in_keys), out_keys=out_keys)
