"""The phase-1 PPO loss: torchrl's ClipPPOLoss plus the teacher's auxiliary terms."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import distributions as D
from torchrl.objectives import ClipPPOLoss

from parkour_torchrl.objectives.moe_ppo import MoEPPOLoss
from parkour_torchrl.modules.teacher import (
    HISTORY_LATENT_KEY,
    PHYS_LATENT_KEY,
    VELOCITY_ESTIMATE_KEY,
)
from parkour_torchrl.objectives.roa import (
    ROA_MAX_COEFF,
    ROA_RAMP_ITERATIONS,
    ROA_START_ITERATION,
    roa_coefficient,
)
from parkour_torchrl import layout

# EP's PPO hyperparameters (legged_gym/envs/base/legged_robot_config.py, LeggedRobotCfgPPO.algorithm).
EP_CLIP_EPSILON: float = 0.2
EP_ENTROPY_COEFF: float = 0.01
EP_CRITIC_COEFF: float = 1.0
VELOCITY_DIM: int = 3  # the velocity part of priv_robot; the rest is zero padding


class TeacherPPOLoss(MoEPPOLoss):
    """Clipped PPO with the teacher's MoE, ROA and velocity-estimator terms.

    A :class:`~parkour_torchrl.objectives.MoEPPOLoss` (itself a
    :class:`~torchrl.objectives.ClipPPOLoss`: EP's defaults: clip 0.2,
    value loss L2 with value clipping, critic coefficient 1, entropy 0.01; the
    advantage is *not* normalised per minibatch: :func:`~parkour_torchrl.objectives.ppo_update`
    normalises it once over the whole batch, as rsl_rl does), the output holds:

    * from :class:`~parkour_torchrl.objectives.MoEPPOLoss`: ``loss_<name>`` for every
      auxiliary loss the policy's modules declare (for the MoE actor ``loss_moe_aux``;
      absent for MLP actors), and the replay of the recorded routing noise, so the
      importance ratio of a fresh batch is exactly 1;
    * ``loss_roa``: ``c(it) * ||z_priv - sg(z_hist)||_2`` with
      ``c = roa_max_coeff * clip((it - roa_start) / roa_ramp, 0, 1)``, where the
      iteration is set with :meth:`set_iteration`; ``roa_coeff`` is logged;
    * ``loss_velocity``: the velocity estimator's MSE to the true velocity
      (the first three entries of both the estimate and ``priv_robot``);
    * ``kl``: the analytic KL(behaviour || current) of the Gaussian policy, the
      signal of :class:`~parkour_torchrl.objectives.AdaptiveKLLearningRate`.

    Sum the ``loss_*`` entries and backpropagate once: the extra terms touch
    disjoint inputs (the velocity estimator only sees detached data), so the
    velocity estimator can have its own optimizer and gradient clip, as in EP.

    Args:
        actor_network: the stochastic policy (``make_teacher_policy``).
        critic_network: the value network (``make_teacher_critic``).
        history_encoder: module writing ``history_latent``; ``None`` disables ROA.
        velocity_estimator: module writing ``velocity_estimate``; ``None`` disables it.

    Keyword Args:
        roa_max_coeff, roa_start, roa_ramp: the ROA schedule (EP 0.1, 2000, 3000).
        clip_epsilon, entropy_coeff, critic_coeff, loss_critic_type, clip_value,
        normalize_advantage: as in ``ClipPPOLoss``, with EP's values as defaults
            (``normalize_advantage=False``: normalise over the batch before, as
            :func:`~parkour_torchrl.objectives.ppo_update` does).
        **kwargs: forwarded to ``ClipPPOLoss``.

    Examples:
        >>> import torch
        >>> from parkour_torchrl.modules.teacher import TeacherModel, example_teacher_observation
        >>> model = TeacherModel("mlp_small")
        >>> loss = TeacherPPOLoss(model.policy, model.critic,
        ...     history_encoder=model.history_encoder, velocity_estimator=model.velocity_estimator)
        >>> with torch.no_grad():
        ...     data = model.critic(model.policy(example_teacher_observation(16)))
        >>> data["advantage"] = torch.randn(16, 1)
        >>> data["value_target"] = torch.randn(16, 1)
        >>> out = loss(data)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective', 'loss_roa', 'loss_velocity']
    """

    @dataclass
    class _AcceptedKeys(ClipPPOLoss._AcceptedKeys):
        """ClipPPOLoss's keys plus the teacher's.

        Attributes:
            loc, scale: the behaviour policy's Gaussian parameters, stored at collection.
            phys_latent: the privileged physics latent written by the policy.
            history_latent: written by the history encoder.
            velocity_estimate: written by the velocity estimator.
            velocity_target: the true (scaled) base velocity, padded.
        """

        loc: NestedKey = "loc"
        scale: NestedKey = "scale"
        phys_latent: NestedKey = PHYS_LATENT_KEY
        history_latent: NestedKey = HISTORY_LATENT_KEY
        velocity_estimate: NestedKey = VELOCITY_ESTIMATE_KEY
        velocity_target: NestedKey = layout.PRIV_ROBOT_KEY

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        actor_network,
        critic_network,
        *,
        history_encoder: TensorDictModule | None = None,
        velocity_estimator: TensorDictModule | None = None,
        roa_max_coeff: float = ROA_MAX_COEFF,
        roa_start: int = ROA_START_ITERATION,
        roa_ramp: int = ROA_RAMP_ITERATIONS,
        clip_epsilon: float = EP_CLIP_EPSILON,
        entropy_coeff: float = EP_ENTROPY_COEFF,
        critic_coeff: float = EP_CRITIC_COEFF,
        loss_critic_type: str = "l2",
        clip_value: bool | float = True,
        normalize_advantage: bool = False,
        **kwargs,
    ) -> None:
        if roa_max_coeff < 0:
            raise ValueError(f"roa_max_coeff must be >= 0, got {roa_max_coeff}")
        # functional=False: the loss trains the policy module itself (no parameter
        # copies), so the policy, its encoders and the MoE can be checkpointed and
        # handed to the student as they are.
        kwargs.setdefault("functional", False)
        super().__init__(
            actor_network,
            critic_network,
            clip_epsilon=clip_epsilon,
            entropy_coeff=entropy_coeff,
            critic_coeff=critic_coeff,
            loss_critic_type=loss_critic_type,
            clip_value=clip_value,
            normalize_advantage=normalize_advantage,
            **kwargs,
        )
        self.history_encoder = history_encoder
        self.velocity_estimator = velocity_estimator
        self.roa_max_coeff = roa_max_coeff
        self.roa_start = roa_start
        self.roa_ramp = roa_ramp
        self.register_buffer("iteration", torch.zeros((), dtype=torch.long))
        self._set_roa_active(0)
        self.register_load_state_dict_post_hook(_after_load)  # the buffer may be loaded rather than set

    def _own_terms(self) -> set[str]:
        return {"loss_roa", "loss_velocity"}

    def set_iteration(self, iteration: int) -> None:
        """Sets the PPO iteration that the ROA schedule reads."""
        if iteration < 0:
            raise ValueError(f"iteration must be >= 0, got {iteration}")
        self.iteration.fill_(int(iteration))
        self._set_roa_active(int(iteration))

    def _set_roa_active(self, iteration: int) -> None:
        # On the host, so that forward can tell whether the ROA weight is zero without
        # reading the iteration buffer, which follows the loss to the GPU.
        coeff = roa_coefficient(iteration, max_coeff=self.roa_max_coeff, start=self.roa_start, ramp=self.roa_ramp)
        self._roa_active = bool(coeff > 0)

    @property
    def roa_coeff(self) -> torch.Tensor:
        return roa_coefficient(self.iteration, max_coeff=self.roa_max_coeff, start=self.roa_start, ramp=self.roa_ramp)

    @property
    def out_keys(self) -> list[str]:
        keys = list(super().out_keys)  # the aux losses included
        keys.append("kl")
        if getattr(self, "history_encoder", None) is not None:
            keys += ["loss_roa", "roa_coeff"]
        if getattr(self, "velocity_estimator", None) is not None:
            keys.append("loss_velocity")
        return keys

    @out_keys.setter
    def out_keys(self, values) -> None:
        self._out_keys = values

    @property
    def minibatch_keys(self) -> list[NestedKey]:
        """The entries that :meth:`forward` reads from a batch whose advantages are computed.

        torchrl's ``in_keys`` lists what the loss needs to compute the advantage itself
        (the next observations, rewards and dones) and not the advantage, value target
        and old value it reads once they are there; :func:`~parkour_torchrl.objectives.ppo_update`
        gathers these entries, and only these, for each minibatch.
        """
        keys = self.tensor_keys
        wanted: list[NestedKey] = [
            *self.actor_network.in_keys, *self.critic_network.in_keys,
            keys.action, keys.sample_log_prob, keys.advantage, keys.value_target, keys.value,
            keys.loc, keys.scale,
        ]
        wanted += self._replay_keys  # replayed: read in addition to the policy's in_keys
        if self.history_encoder is not None:
            wanted += self.history_encoder.in_keys
        if self.velocity_estimator is not None:
            wanted += [*self.velocity_estimator.in_keys, keys.velocity_target]
        return list(dict.fromkeys(_unravel(k) for k in wanted))

    def add_policy_terms(self, td_out: TensorDictBase, tensordict: TensorDictBase,
                         policy_output: TensorDictBase) -> None:
        """The aux losses (:class:`MoEPPOLoss`), then the KL, ROA and velocity terms."""
        super().add_policy_terms(td_out, tensordict, policy_output)
        policy_td = policy_output
        keys = self.tensor_keys

        with torch.no_grad():
            old_loc = _require(tensordict, keys.loc, "the KL to the behaviour policy")
            old_scale = _require(tensordict, keys.scale, "the KL to the behaviour policy")
            old = D.Independent(D.Normal(old_loc, old_scale), 1)
            new = D.Independent(D.Normal(policy_td.get(keys.loc), policy_td.get(keys.scale)), 1)
            td_out.set("kl", D.kl_divergence(old, new).mean())

        if self.history_encoder is not None:
            z_priv = _require(policy_td, keys.phys_latent, "the ROA term (the policy's privileged latent)")
            coeff = self.roa_coeff.to(z_priv.device)
            if self._roa_active:
                with torch.no_grad():
                    z_hist = self.history_encoder(tensordict.select(*self.history_encoder.in_keys)).get(
                        keys.history_latent)
                loss_roa = coeff * (z_priv - z_hist).norm(p=2, dim=-1).mean()
            else:
                # c(it) = 0 (EP: the first 2000 iterations): the term and its gradient are
                # exactly zero whatever z_hist is, so the history encoder's forward pass is
                # skipped (7.6 ms of a teacher minibatch's ~85 ms on CPU, measured).
                loss_roa = z_priv.new_zeros(())
            td_out.set("loss_roa", loss_roa)
            td_out.set("roa_coeff", coeff)

        if self.velocity_estimator is not None:
            est = self.velocity_estimator(tensordict.select(*self.velocity_estimator.in_keys)).get(keys.velocity_estimate)
            target = _require(tensordict, keys.velocity_target, "the velocity estimator's target")
            td_out.set(
                "loss_velocity",
                torch.nn.functional.mse_loss(est[..., :VELOCITY_DIM], target[..., :VELOCITY_DIM].detach()),
            )


def _require(td: TensorDictBase, key: NestedKey, purpose: str) -> torch.Tensor:
    value = td.get(key, None)
    if value is None:
        raise KeyError(f"{purpose} needs the entry {key!r}, which the batch lacks (set it with loss.set_keys)")
    return value


def _after_load(module: TeacherPPOLoss, incompatible_keys) -> None:
    # a module-level function, not a lambda: the loss stays picklable
    module._set_roa_active(int(module.iteration))


def _unravel(key: NestedKey) -> NestedKey:
    # ("a",) and "a" name the same entry: one spelling, so that duplicates collapse
    return key[0] if isinstance(key, tuple) and len(key) == 1 else key


def total_loss(loss_td: TensorDictBase) -> torch.Tensor:
    """The sum of the ``loss_*`` entries of a loss output (what to backpropagate).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> float(total_loss(TensorDict({"loss_a": torch.tensor(1.0), "loss_b": torch.tensor(2.0), "kl": torch.tensor(5.0)})))
        3.0
    """
    terms = [v for k, v in loss_td.items() if isinstance(k, str) and k.startswith("loss_")]
    if not terms:
        raise ValueError(f"no loss_* entry in the loss output; keys are {list(loss_td.keys())}")
    return torch.stack(terms).sum()
