"""The env's per-env episode state: one tensorclass that flows through the step, and a step that gives exactly what it gave."""

from __future__ import annotations

import hashlib

import pytest
import torch

from parkour_torchrl.envs import ParkourEnv

# sha256 (first 16 hex digits) of every tensor a rollout hands out, recorded at 4138d18,
# before the episode state was one tensorclass: the refactor changed no bit on CPU
# (MuJoCo and torch CPU kernels of this environment; another CPU may round differently)
SCENARIOS = {
    # action delay, a random initial episode step, command resampling every 5 steps,
    # pushes every 10, episodes of 25 steps: resets, the per-tile reset cache
    "delayed": dict(num_envs=6, terrain={"num_rows": 2, "num_cols": 6, "seed": 0}, action_delay=True,
                    random_initial_episode_length=True, command_resample_s=0.1, episode_length_s=0.5,
                    randomization={"push_interval_s": 0.2, "push_vel_xy": 0.5}),
    # spawn jitter (a forward on every reset), goals that switch (a wide reach radius),
    # the curriculum moving envs at their resets
    "jittered": dict(num_envs=5, terrain={"num_rows": 3, "num_cols": 6, "seed": 1}, spawn_xy_range=0.2,
                     spawn_yaw_range=0.5, goal_reach_radius=1.5, goal_reach_delay_s=0.04, episode_length_s=0.4,
                     command_resample_s=0.06, curriculum={"max_init_level": 2}),
}
EXPECTED: dict[str, dict[str, str]] = {
    "delayed": {"reset": "70a8c1b7ee6ba60b", "next": "707ce0461a5d490f", "reward": "f4b3647a5c353c1c",
                "done": "5207c0c7d7a119b8", "after_reset": "c2cc0de0cd8bab8d", "info": "66d46d98e96f5625"},
    "jittered": {"reset": "5c8e7b60da46c00f", "next": "3b6a1bf724e14f21", "reward": "dcf295c6f123bd13",
                 "done": "3d82d89919034201", "after_reset": "6699508c50805c1c", "info": "48d09745cc6cc287"},
}


def rollout_fingerprint(settings: dict, steps: int = 30) -> dict[str, str]:
    """sha256 of the reset, step and after-reset outputs, rewards, dones and per-env info of a seeded rollout."""
    env = ParkourEnv(**settings, num_threads=1, seed=0)
    generator = torch.Generator().manual_seed(0)
    hashes = {group: hashlib.sha256() for group in ("reset", "next", "reward", "done", "after_reset", "info")}

    def feed(group, td, keys=None):
        for key in sorted(td.keys(include_nested=True, leaves_only=True), key=str):
            if keys is None or key in keys:
                hashes[group].update(str(key).encode())
                hashes[group].update(td.get(key).contiguous().numpy().tobytes())

    td = env.reset()
    feed("reset", td)
    for _ in range(steps):
        td["action"] = torch.rand(env.num_envs, 12, generator=generator) * 6 - 3
        stepped, td = env.step_and_maybe_reset(td)
        nxt = stepped["next"]
        feed("reward", nxt, {"reward"})
        feed("done", nxt, {"done", "terminated", "truncated"})
        feed("next", nxt.exclude("reward", "done", "terminated", "truncated"))
        feed("after_reset", td.exclude("action"))
        for value in (env.goal_index, env.command_vel, env.terrain_levels, env.sim.qvel):
            hashes["info"].update(value.contiguous().numpy().tobytes())
    return {group: h.hexdigest()[:16] for group, h in hashes.items()}


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_rollout_is_bit_for_bit_the_recorded_one(scenario):
    assert rollout_fingerprint(SCENARIOS[scenario]) == EXPECTED[scenario]


if __name__ == "__main__":
    for name in sorted(SCENARIOS):
        print(name, rollout_fingerprint(SCENARIOS[name]))
