"""Clipped PPO for policies with MoE layers: the aux losses in the output, the routing noise replayed.

TorchRL's :class:`~torchrl.objectives.ClipPPOLoss` re-runs the policy on each minibatch
and keeps only the distribution. For a sparsely gated MoE that loses two things: the
load-balancing loss the layer writes (it never reaches the total loss), and the routing
noise of collection (the layer draws anew, so the experts, and with them the action
mean, differ from those that chose the action: on a fresh batch the importance ratio is
not 1 and samples are clipped before any update). :class:`MoEPPOLoss` restores both for
any module that declares them (:mod:`parkour_torchrl.modules.auxiliary`:
:class:`~parkour_torchrl.modules.SparseMoEModule`, :class:`~parkour_torchrl.modules.MoEActor`,
or a module of your own), on public TorchRL and PyTorch API only: module forward hooks
read the policy's output, an attribute flag makes the layers replay their noise.

Examples:
    Two MoE layers in a user's own TorchRL pipeline (its keys and widths; TorchRL's
    collector, GAE and optimiser), each layer's balancing loss kept apart by name:

    >>> import torch
    >>> from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
    >>> from torchrl.collectors import Collector
    >>> from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
    >>> from torchrl.objectives.value import GAE
    >>> from parkour_torchrl.envs import ParkourEnv
    >>> from parkour_torchrl.modules import SparseMoE, SparseMoEModule
    >>> env = ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]},
    ...                  num_threads=1, seed=0)
    >>> obs = ("critic", "proprio")  # any entry: here the 48 noise-free proprio values
    >>> actor = ProbabilisticActor(TensorDictSequential(
    ...     SparseMoEModule(SparseMoE(48, 64, num_experts=8, top_k=2), in_keys=[obs], out_keys=["h"], prefix="moe1"),
    ...     SparseMoEModule(SparseMoE(64, 24, num_experts=8, top_k=2), in_keys=["h"], out_keys=["param"], prefix="moe2"),
    ...     TensorDictModule(NormalParamExtractor(), in_keys=["param"], out_keys=["loc", "scale"]),
    ... ), in_keys=["loc", "scale"], distribution_class=TanhNormal, return_log_prob=True, spec=env.action_spec)
    >>> critic = ValueOperator(torch.nn.Linear(48, 1), in_keys=[obs])
    >>> loss, gae = MoEPPOLoss(actor, critic), GAE(gamma=0.99, lmbda=0.95, value_network=critic)
    >>> optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    >>> for data in Collector(env, actor, frames_per_batch=8, total_frames=8):
    ...     with torch.no_grad():
    ...         _ = gae(data)
    ...     out = loss(data.reshape(-1))
    ...     sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    ...     optim.step(); optim.zero_grad()
    >>> sorted(k for k in out.keys() if k.endswith("_aux")), float(out["clip_fraction"])
    (['loss_moe1_aux', 'loss_moe2_aux'], 0.0)
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.objectives import ClipPPOLoss

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.modules.auxiliary import aux_loss_keys, aux_loss_terms, replay_keys, replay_recorded_noise

__all__ = ["AUX_LOSS_MODES", "MoEPPOLoss"]

AUX_LOSS_MODES: tuple[str, ...] = ("separate", "sum")


class MoEPPOLoss(ClipPPOLoss):
    """:class:`~torchrl.objectives.ClipPPOLoss` that adds the policy's auxiliary losses and replays its noise.

    A drop-in replacement in any ``ClipPPOLoss`` pipeline (collector, GAE, replay
    buffer, optimiser: nothing else changes). On top of ``ClipPPOLoss``'s output:

    * ``loss_<name>`` for every auxiliary loss declared inside the actor (one per MoE
      layer: ``loss_moe_aux`` for the default prefix), the mean of the entry the layer
      wrote in the loss's own pass over the minibatch, with its graph; or, with
      ``aux_losses="sum"``, one ``loss_aux`` summing them. Sum the ``loss_*`` entries
      and backpropagate, as with any TorchRL loss;
    * routing replay: while the loss re-runs the policy, the modules that declare
      ``replay_keys`` (the MoE layers' noise) read the noise recorded at collection
      instead of drawing, so the gates are those that chose the action and the
      importance ratio of a fresh batch is exactly 1. The batch must hold the recorded
      entries (a collector keeps every entry the policy writes); :attr:`in_keys` lists them.

    Subclasses add terms of their own from the policy's output by overriding
    :meth:`add_policy_terms` (as :class:`~parkour_torchrl.objectives.TeacherPPOLoss` does).

    Args:
        actor_network: the stochastic policy (a ``ProbabilisticTensorDictSequential``).
        critic_network: the value network, as for ``ClipPPOLoss``.

    Keyword Args:
        aux_losses: ``"separate"`` (one ``loss_<name>`` per declared loss) or ``"sum"``
            (one ``loss_aux``).
        replay_noise: replay the recorded noise (default); ``False`` lets the layers draw,
            as a plain ``ClipPPOLoss``.
        **kwargs: forwarded to ``ClipPPOLoss``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
        >>> from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
        >>> from parkour_torchrl.modules import SparseMoE, SparseMoEModule
        >>> actor = ProbabilisticActor(
        ...     TensorDictSequential(
        ...         SparseMoEModule(SparseMoE(6, 4, num_experts=4, top_k=2), in_keys=["observation"], out_keys=["param"]),
        ...         TensorDictModule(NormalParamExtractor(), in_keys=["param"], out_keys=["loc", "scale"]),
        ...     ),
        ...     in_keys=["loc", "scale"], distribution_class=TanhNormal, return_log_prob=True,
        ... )
        >>> critic = ValueOperator(torch.nn.Linear(6, 1), in_keys=["observation"])
        >>> loss = MoEPPOLoss(actor, critic)
        >>> with torch.no_grad():
        ...     data = actor(TensorDict(observation=torch.randn(32, 6), batch_size=[32]))
        >>> data["advantage"], data["value_target"] = torch.randn(32, 1), torch.randn(32, 1)
        >>> out = loss(data)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_moe_aux', 'loss_objective']
        >>> float(out["clip_fraction"]), round(float(out["mean_ratio"]), 6)
        (0.0, 1.0)
    """

    def __init__(
        self,
        actor_network,
        critic_network=None,
        *,
        aux_losses: str = "separate",
        replay_noise: bool = True,
        **kwargs,
    ) -> None:
        if aux_losses not in AUX_LOSS_MODES:
            raise ConfigError(f"aux_losses must be one of {AUX_LOSS_MODES}, got {aux_losses!r}")
        super().__init__(actor_network, critic_network, **kwargs)
        self.aux_losses = aux_losses
        self.replay_noise = bool(replay_noise)
        # What the actor declares (modules.auxiliary), read once: not searched per minibatch.
        self._aux_loss_keys: dict[str, NestedKey] = aux_loss_keys(self.actor_network)
        self._replay_keys: list[NestedKey] = replay_keys(self.actor_network) if self.replay_noise else []
        own = {"loss_objective", "loss_critic", "loss_entropy", *self._own_terms()}
        names = ["aux"] if aux_losses == "sum" and self._aux_loss_keys else list(self._aux_loss_keys)
        clashes = sorted(name for name in names if f"loss_{name}" in own)
        if clashes:
            raise ConfigError(f"auxiliary loss names {clashes} would overwrite the PPO loss's own terms {sorted(own)}")
        # The policy's modules whose outputs the loss reads (in place: the same
        # tensordict); hooks are registered only for the duration of forward.
        self._policy_modules = [
            m for m in self.actor_network.modules() if isinstance(m, TensorDictModuleBase) and m is not self.actor_network
        ]
        self._policy_td: TensorDictBase | None = None

    def _own_terms(self) -> set[str]:
        """Names of the ``loss_*`` terms a subclass adds (checked against the aux-loss names)."""
        return set()

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = list(super().in_keys)
        return keys + [k for k in getattr(self, "_replay_keys", []) if k not in keys]

    @in_keys.setter
    def in_keys(self, values) -> None:
        self._in_keys = values

    @property
    def out_keys(self) -> list[str]:
        keys = list(super().out_keys)
        declared = getattr(self, "_aux_loss_keys", {})
        if getattr(self, "aux_losses", "separate") == "sum":
            keys += ["loss_aux"] if declared else []
        else:
            keys += [f"loss_{name}" for name in declared]
        return keys

    @out_keys.setter
    def out_keys(self, values) -> None:
        self._out_keys = values

    @contextlib.contextmanager
    def _capture_policy_output(self) -> Iterator[None]:
        # The first output: the actor runs before the critic in ClipPPOLoss.forward, and
        # TensorDict modules write in place, so the first module's output is the
        # tensordict that all the policy's modules (and the distribution) wrote into.
        def hook(module, args, output):
            if self._policy_td is None:
                self._policy_td = output

        handles = [m.register_forward_hook(hook) for m in self._policy_modules]
        try:
            yield
        finally:
            for handle in handles:
                handle.remove()

    def aux_loss_terms(self, policy_output: TensorDictBase) -> dict[str, torch.Tensor]:
        """The auxiliary-loss entries of the output, read from the policy's pass over the minibatch."""
        terms = aux_loss_terms(policy_output, self._aux_loss_keys)
        if self.aux_losses == "sum" and terms:
            return {"loss_aux": torch.stack(list(terms.values())).sum()}
        return terms

    def add_policy_terms(self, td_out: TensorDictBase, tensordict: TensorDictBase,
                         policy_output: TensorDictBase) -> None:
        """Adds entries computed from the policy's output to the loss output (the aux losses here).

        Args:
            td_out: ``ClipPPOLoss``'s output, to complete in place.
            tensordict: the minibatch given to :meth:`forward`.
            policy_output: what the policy wrote in the loss's pass (its distribution
                parameters, gates, aux losses and every intermediate entry).
        """
        for name, term in self.aux_loss_terms(policy_output).items():
            td_out.set(name, term)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        replay = replay_recorded_noise(self.actor_network) if self._replay_keys else contextlib.nullcontext()
        self._policy_td = None
        with replay, self._capture_policy_output():
            td_out = super().forward(tensordict)
        policy_td, self._policy_td = self._policy_td, None  # not kept: it holds the minibatch's graph
        if policy_td is None:
            raise RuntimeError(f"{type(self).__name__}: the actor's modules did not run in the loss's forward pass")
        self.add_policy_terms(td_out, tensordict, policy_td)
        return td_out
