"""The env's per-env episode state: one tensorclass that flows through the step, and a step that gives exactly what it gave."""

from __future__ import annotations

import hashlib

import pytest
import torch

from parkour_torchrl import layout
from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.envs.episode import EpisodeState
from parkour_torchrl.envs.events import EventContext, EventSchedule, EventTerm, push_base, resample_command
from parkour_torchrl.errors import ConfigError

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


def _small_env(**settings):
    return ParkourEnv(**{"num_envs": 3, "terrain": {"num_rows": 2, "num_cols": 6}, "num_threads": 1, "seed": 0,
                         **settings})


def test_one_episode_state_flows_through_the_step_and_comes_back():
    env = _small_env()
    episode = env.episode
    assert isinstance(episode, EpisodeState) and episode.batch_size == torch.Size([3])
    action = torch.full((3, 12), 9.0)  # clipped to ACTION_CLIP
    td = env.step(env.reset().set("action", action))
    assert env.episode is episode  # the same state, carried forward in place
    assert torch.equal(episode.last_action, torch.full((3, 12), 4.8))  # one buffer: the applied delayed action too
    scale = layout.PROPRIO_SCALES["last_action"]
    assert torch.equal(td["next", "proprio", "last_action"], (episode.last_action * scale).float())
    assert episode.episode_step.tolist() == [1, 1, 1] and bool(episode.stepped.all())
    assert torch.equal(episode.last_joint_vel, env._reader.read(env.sim).joint_vel)
    env.reset(td["next"].set("_reset", torch.tensor([[False], [True], [False]])))
    assert episode.episode_step.tolist() == [1, 0, 1]  # a new episode starts from zero there
    assert episode.last_action[1].abs().sum() == 0 and episode.last_action[0].abs().sum() > 0


def test_the_events_come_from_the_config_with_their_intervals():
    env = _small_env(command_resample_s=0.1, randomization={"push_interval_s": 0.3, "push_vel_xy": 0.7})
    command, push = env.events.terms["command"], env.events.terms["push"]
    assert (command.func, command.per_env, command.when, command.interval_steps(env.dt)) == (
        resample_command, True, "post_physics", 5)
    assert (push.func, push.per_env, push.when, push.interval_steps(env.dt), push.params) == (
        push_base, False, "post_step", 15, {"vel_xy": 0.7})
    assert sorted(_small_env(command_resample_s=None, randomization={"push_interval_s": None}).events.terms) == []


def test_an_event_term_runs_on_its_clock():
    calls = []

    def record(ctx, tag):
        calls.append((tag, None if ctx.due is None else ctx.due.tolist()))

    schedule = EventSchedule({"every_env": EventTerm(record, 0.04, per_env=True, params={"tag": "env"}),
                              "global": EventTerm(record, 0.06, when="post_physics", params={"tag": "all"})}, 0.02)
    episode = EpisodeState.zeros(2, num_goals=8)
    ctx = EventContext(sim=None, indices=None, episode=episode, generator=torch.Generator())
    for step in range(1, 5):
        episode.episode_step += torch.tensor([1, 2])
        schedule.run("post_physics", ctx, step)
        schedule.run("post_step", ctx, step)
    assert calls == [("env", [False, True]), ("env", [True, True]), ("all", None), ("env", [False, True]),
                     ("env", [True, True])]


def test_a_custom_event_term_acts_in_the_env():
    env = _small_env(command_resample_s=None)

    def fix_command(ctx, value):
        ctx.episode.command_vel = torch.where(ctx.due, torch.full_like(ctx.episode.command_vel, value),
                                              ctx.episode.command_vel)

    env.events = EventSchedule({"fixed": EventTerm(fix_command, 0.04, per_env=True, when="post_physics",
                                                   params={"value": 0.9})}, env.dt)
    td = env.reset()
    before = env.command_vel
    for step in range(2):
        td = env.step(td.set("action", torch.zeros(3, 12)))["next"]
        expected = before if step == 0 else torch.full((3,), 0.9, dtype=before.dtype)
        assert torch.equal(env.command_vel, expected)


@pytest.mark.parametrize("settings, match", [
    ({"interval_s": 0.0}, "EventTerm.interval_s must be"),
    ({"interval_s": 1.0, "when": "later"}, "EventTerm.when must be one of"),
    ({"interval_s": 1.0, "per_env": 1}, "EventTerm.per_env must be a bool"),
])
def test_a_bad_event_term_is_rejected_in_one_line(settings, match):
    with pytest.raises(ConfigError, match=match):
        EventTerm(push_base, **settings)
