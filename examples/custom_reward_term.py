"""A reward term of your own, added to ParkourEnv's paper Table III terms without editing the package.

The term keeps the base at a target height above the ground *under it* (the Table III
terms only see the base's own height and velocity). The ground height under the base is
not in the :class:`~parkour_torchrl.envs.RewardContext`, so the term declares it as an
input: a function ``(env, state) -> (n,)`` (``env`` seen as an
:class:`~parkour_torchrl.envs.EnvView`) that the env evaluates after the physics of
every step and hands to the term as ``ctx.input("ground_under_base")``. The term is a
plain function of the context, so it is tested on hand-built tensors, without an env
(``tests/examples/test_custom_reward_term.py``).

Run::

    python examples/custom_reward_term.py
"""

from __future__ import annotations

import torch

from parkour_torchrl.envs import EnvView, ParkourEnv, RewardContext, RewardTerm
from parkour_torchrl.envs.state import RobotState


def ground_under_base(env: EnvView, state: RobotState) -> torch.Tensor:
    """(n,) terrain height at the base's xy: the env's batched height look-up (not part of the context)."""
    return env.terrain.height_at(state.base_pos[:, :2].float()).to(state.base_pos.dtype)


def base_height_error(ctx: RewardContext, target: float = 0.3) -> torch.Tensor:
    """(height of the base above the ground under it - target)^2, (n,): weight it negative to penalise."""
    height = ctx.state.base_pos[:, 2] - ctx.input("ground_under_base")
    return (height - target).square()


#: The term as the env takes it: the function, its weight, its parameters and the input it reads.
BASE_HEIGHT = RewardTerm(base_height_error, weight=-2.0, params={"target": 0.3},
                         inputs={"ground_under_base": ground_under_base})


def make_env(**settings) -> ParkourEnv:
    """A ParkourEnv whose reward adds ``("reward_terms", "base_height")`` to the paper's terms."""
    rewards = {**settings.pop("rewards", {}), "base_height": BASE_HEIGHT}
    return ParkourEnv(rewards=rewards, **settings)


def main(num_envs: int = 8, steps: int = 50) -> None:
    env = make_env(num_envs=num_envs, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0)
    td = env.rollout(steps, break_when_any_done=False)
    terms = td["next", "reward_terms"]
    print(f"reward terms: {sorted(terms.keys())}")
    print(f"base_height per step (scaled, mean): {terms['base_height'].mean():.5f}; "
          f"total reward per step: {td['next', 'reward'].mean():.5f}")


if __name__ == "__main__":
    main()
