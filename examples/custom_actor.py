"""Train the teacher with an actor of your own, defined here, outside the package.

Two networks from the 591-wide actor input to the 12 action means, plain ``torch.nn``:

1. :class:`ResidualMLP`: a stem, residual ELU blocks and a linear head;
2. :class:`ResidualMLPWithActionPenalty`: the same, with an auxiliary loss. It declares
   the loss's name in ``aux_loss_names`` and returns ``(loc, loss)``; the teacher's
   PPO loss then reports ``loss_action_l2`` beside its own terms and the total loss
   that is backpropagated includes it (``parkour_torchrl.modules.auxiliary`` is the
   interface; the MoE actor's load-balancing loss goes the same way).

``TeacherModel(ResidualMLP())`` puts the network where a zoo actor would be: after the
scandots and physics encoders, before the Gaussian head. The script collects one small
batch on a ``ParkourEnv`` (4 envs, 8 steps), takes one PPO gradient step through
:class:`~parkour_torchrl.objectives.TeacherPPOLoss`, and saves and reloads the model: a
network's constructor is yours, so reloading takes a fresh one
(``TeacherModel.from_checkpoint(path, actor=ResidualMLP())``). Run::

    python examples/custom_actor.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import torch
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.objectives.value import GAE

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.layout import ACTION_DIM, ACTOR_INPUT_DIM
from parkour_torchrl.modules import TeacherModel, count_parameters
from parkour_torchrl.modules.teacher import ACTOR_INPUT_KEY, teacher_env_transforms
from parkour_torchrl.objectives import TeacherPPOLoss, total_loss
from parkour_torchrl.utils import make_training_checkpoint, save_checkpoint


class ResidualMLP(nn.Module):
    """``x -> stem -> (x + block(x)) * blocks -> head``, ELU inside each block.

    Args:
        width: the hidden width.
        blocks: the number of residual blocks.
    """

    def __init__(self, width: int = 256, blocks: int = 2) -> None:
        super().__init__()
        self.stem = nn.Sequential(nn.Linear(ACTOR_INPUT_DIM, width), nn.ELU())
        self.blocks = nn.ModuleList(
            nn.Sequential(nn.Linear(width, width), nn.ELU(), nn.Linear(width, width)) for _ in range(blocks)
        )
        self.head = nn.Sequential(nn.ELU(), nn.Linear(width, ACTION_DIM))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        hidden = self.stem(x)
        for block in self.blocks:
            hidden = hidden + block(hidden)
        return self.head(hidden)


class ResidualMLPWithActionPenalty(ResidualMLP):
    """:class:`ResidualMLP` with an auxiliary loss: ``weight * mean(loc**2)``, small actions.

    ``aux_loss_names`` is the declaration; ``forward`` returns the losses after the
    action mean, in the same order, each a scalar over the batch, already weighted.
    """

    aux_loss_names = ("action_l2",)

    def __init__(self, width: int = 256, blocks: int = 2, weight: float = 1e-2) -> None:
        super().__init__(width, blocks)
        self.weight = weight

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = super().forward(x)
        return loc, self.weight * loc.square().mean()


def collect_batch(model: TeacherModel, num_envs: int = 4, steps: int = 8, seed: int = 0):
    """One GAE-annotated batch ``(num_envs, steps)`` of ``model``'s policy on a small ParkourEnv."""
    env = TransformedEnv(
        ParkourEnv(num_envs=num_envs, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=seed),
        teacher_env_transforms(),
    )
    collector = Collector(env, model.policy, frames_per_batch=num_envs * steps, total_frames=-1,
                          auto_register_policy_transforms=False)  # the env above has every transform it needs
    batch = next(iter(collector))
    collector.shutdown()
    with torch.no_grad():
        GAE(gamma=0.99, lmbda=0.95, value_network=model.critic, average_gae=False)(batch)
    return batch


def ppo_step(model: TeacherModel, batch, lr: float = 1e-3) -> dict[str, float]:
    """One gradient step of the teacher's PPO loss (its own terms and the actor's) on ``batch``."""
    loss = TeacherPPOLoss(model.policy, model.critic, history_encoder=model.history_encoder,
                          velocity_estimator=model.velocity_estimator)
    optimizer = torch.optim.Adam(model.actor_critic_parameters(), lr=lr)
    out = loss(batch.reshape(-1))
    total = total_loss(out)
    optimizer.zero_grad()
    total.backward()
    optimizer.step()
    figures = {key: float(value) for key, value in out.detach().items() if key.startswith("loss_")}
    figures["total"] = float(total.detach())
    return figures


def main() -> None:
    torch.manual_seed(0)
    for net in (ResidualMLP(), ResidualMLPWithActionPenalty()):
        model = TeacherModel(net)
        total, active = count_parameters(model.actor)
        batch = collect_batch(model)
        probe = batch[:, 0].select(ACTOR_INPUT_KEY).clone()
        with torch.no_grad():
            before = model.actor(probe.clone())["loc"]
        figures = ppo_step(model, batch)
        with torch.no_grad():
            after = model.actor(probe.clone())["loc"]
        print(f"{model.name}: {total / 1e6:.3f}M parameters ({active / 1e6:.3f}M active); one PPO step: "
              + ", ".join(f"{k} {v:.4f}" for k, v in figures.items()))
        print(f"  mean |change| of the action mean after the step: {float((after - before).abs().mean()):.2e}")

        with tempfile.TemporaryDirectory() as tmp:
            path = save_checkpoint(make_training_checkpoint(iteration=0, model=model, optimizers={}),
                                   Path(tmp) / "last.pt")
            reloaded = TeacherModel.from_checkpoint(path, actor=type(net)())
        with torch.no_grad():
            same = torch.equal(reloaded.actor(probe.clone())["loc"], after)
        print(f"  reloaded with actor={type(net).__name__}(): same actions {same}")


if __name__ == "__main__":
    main()
