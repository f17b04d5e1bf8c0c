"""A termination of your own, added to ParkourEnv's EP terminations without editing the package.

EP ends an episode on roll, pitch, a fall below the tile's ground, the time-out and the
last goal passed (:data:`~parkour_torchrl.envs.EP_TERMINATION_TERMS`). Here a robot that
strays sideways off its course, more than ``max_offset`` from the line of its spawn
point along the tile (whose goals lie along +x), fails its episode too. The term is a
plain function of the :class:`~parkour_torchrl.envs.TerminationContext`, so it is tested
on hand-built tensors, without an env (``tests/examples/test_custom_termination.py``).

Run::

    python examples/custom_termination.py
"""

from __future__ import annotations

import torch

from parkour_torchrl.envs import ParkourEnv, TerminationContext, TerminationTerm


def strayed_off_course(ctx: TerminationContext, max_offset: float = 1.0) -> torch.Tensor:
    """(n,) bool: the base is more than ``max_offset`` (m) sideways from its spawn point's line along x."""
    return (ctx.state.base_pos[:, 1] - ctx.spawn[:, 1]).abs() > max_offset


#: A failure (``terminated``), not a time-out: the value function does not bootstrap past it.
OFF_COURSE = TerminationTerm(strayed_off_course, params={"max_offset": 1.0})


def make_env(**settings) -> ParkourEnv:
    """A ParkourEnv that also ends an episode ``terminated`` when its robot strays off course."""
    terminations = {**settings.pop("terminations", {}), "off_course": OFF_COURSE}
    return ParkourEnv(terminations=terminations, **settings)


def main(num_envs: int = 8, steps: int = 100) -> None:
    env = make_env(num_envs=num_envs, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0)
    td = env.rollout(steps, break_when_any_done=False)
    print(f"termination terms: {list(env.termination_terms)}")
    print(f"episodes ended terminated in {steps} steps of {num_envs} envs under random actions: "
          f"{int(td['next', 'terminated'].sum())}")


if __name__ == "__main__":
    main()
