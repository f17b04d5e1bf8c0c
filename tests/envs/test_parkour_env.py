import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from parkour_torchrl import layout
from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots import go2
from tests.envs.test_backend import subtree_masses

SMALL_GRID = {"num_rows": 3, "num_cols": 6}
FLAT_GRID = {"num_rows": 2, "num_cols": 1, "types": ["flat"], "weights": [1.0]}
NO_PUSH = {"push_interval_s": None}


def _env(n=4, **kw):
    kw.setdefault("terrain", SMALL_GRID)
    kw.setdefault("num_threads", 1)
    kw.setdefault("seed", 0)
    return ParkourEnv(num_envs=n, **kw)


def _zero_action(env):
    return TensorDict({"action": torch.zeros(env.num_envs, go2.NUM_JOINTS)}, batch_size=env.batch_size)


@pytest.fixture(scope="module")
def env():
    return _env(4)


def test_specs_pass_check_env_specs_also_breaking_on_both(env):
    check_env_specs(env, seed=0)
    check_env_specs(env, seed=0, break_when_any_done="both")
    obs = env.observation_spec
    for c, w in layout.PROPRIO_DIMS.items():
        assert obs[layout.PROPRIO_KEY, c].shape == (4, w)
    assert obs[layout.CRITIC_PROPRIO_KEY].shape == (4, layout.PROPRIO_DIM)
    assert obs[layout.SCANDOTS_KEY].shape == (4, layout.SCANDOTS_DIM)
    assert obs[layout.PRIV_PHYS_KEY].shape == (4, layout.PRIV_PHYS_DIM)
    assert obs[layout.PRIV_ROBOT_KEY].shape == (4, layout.PRIV_ROBOT_DIM)
    assert set(obs[layout.REWARD_TERMS_KEY].keys()) == set(env.reward_scales)
    assert env.mj_model.opt.timestep == go2.SIM_DT and env.dt == pytest.approx(go2.POLICY_DT)


def test_critic_proprio_is_the_concatenation_of_the_components(env):
    td = env.rollout(3)
    flat = torch.cat([td["next", layout.PROPRIO_KEY, c] for c in layout.PROPRIO_KEYS], dim=-1)
    torch.testing.assert_close(flat, td["next", *layout.CRITIC_PROPRIO_KEY])
    assert set(td["next", "proprio", "foot_contact"].unique().tolist()) <= {-0.5, 0.5}


def test_reward_terms_add_up_to_reward_and_total_is_clipped_at_zero():
    env = _env(4, randomization=NO_PUSH, clip_reward_at_zero=False)
    td = env.rollout(10)
    terms = torch.stack([td["next", "reward_terms", t] for t in env.reward_scales], 0).sum(0)
    torch.testing.assert_close(terms, td["next", "reward"], rtol=1e-5, atol=1e-6)
    clipped = _env(4, randomization=NO_PUSH).rollout(10)
    assert (clipped["next", "reward"] >= 0).all()


def test_termination_penalty_is_added_after_the_clip_on_the_failing_step_only():
    # Upside down at the start: roll past EP's 1.5 rad ends the first step as a failure.
    kwargs = dict(terrain=FLAT_GRID, randomization=NO_PUSH, reset_joint_noise=None)
    plain, penalised = _env(2, **kwargs), _env(2, termination_penalty=-3.0, **kwargs)
    rewards = []
    for env in (plain, penalised):
        env.reset()
        env.sim.qpos[0, 3:7] = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=env.sim.qpos.dtype)  # env 0 upside down
        env.sim.forward(torch.arange(2))
        out = env.step(_zero_action(env))["next"]
        assert out["terminated"][:, 0].tolist() == [True, False]
        rewards.append(out["reward"][:, 0])
    assert rewards[0][0] >= 0  # the clip at 0 holds before the penalty
    torch.testing.assert_close(rewards[1], rewards[0] + torch.tensor([-3.0, 0.0]))


def test_standing_still_under_zero_actions_stays_alive_5s_on_flat_ground():
    # A COM offset of up to 0.2 m (paper Table II) can lift a foot; the rest is randomised.
    env = _env(2, terrain=FLAT_GRID, randomization={**NO_PUSH, "com_offset": (0.0, 0.0)}, reset_joint_noise=None)
    env.reset()
    td = _zero_action(env)
    for _ in range(int(5.0 / env.dt)):
        out = env.step(td)["next"]
        assert not out["done"].any()
    z = env.sim.qpos[:, 2] - env.episode.spawn[:, 2]
    assert ((z > 0.2) & (z < 0.36)).all()
    assert (out["episode_distance"] < 0.1).all()
    assert out["proprio", "foot_contact"].eq(0.5).all()


def test_robot_dropped_upside_down_terminates():
    env = _env(2, terrain=FLAT_GRID, randomization=NO_PUSH)
    env.reset()
    env.sim.qpos[0, 3:7] = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=torch.float64)  # roll pi
    out = env.step(_zero_action(env))["next"]
    assert out["terminated"].squeeze(-1).tolist() == [True, False]
    assert not out["truncated"].any()


def test_goals_advance_when_the_base_is_moved_onto_them():
    env = _env(1, terrain=FLAT_GRID, randomization=NO_PUSH)
    env.reset()
    goals = env.terrain.goals[env.terrain_levels, env.terrain_cols][0].double()
    for k in range(3):
        assert env.goal_index.item() == k
        for _ in range(6):  # 0.1 s on the goal, then the switch
            env.sim.qpos[0, :2] = goals[k, :2]
            env.step(_zero_action(env))
    assert env.goal_index.item() == 3
    heading = env.rollout(5)["next", "heading"][0, -1]
    assert heading.abs().max() < math.pi


def test_curriculum_promotes_walkers_and_demotes_stayers():
    env = _env(2, terrain={"num_rows": 4, "num_cols": 6}, randomization=NO_PUSH,
               curriculum={"max_init_level": 1})
    env.reset()
    env.step(_zero_action(env))
    before = env.terrain_levels
    env.sim.qpos[0, 0] += 15.0  # far beyond 0.8 * v_cmd * 20 s for v_cmd <= 0.8
    env.reset(TensorDict({"_reset": torch.ones(2, 1, dtype=torch.bool)}, batch_size=[2]))
    after = env.terrain_levels
    assert after[0] == before[0] + 1
    assert after[1] == max(before[1] - 1, 0)
    # the env was moved onto its new tile
    assert torch.allclose(env.episode.spawn[0, :2].float(), env.terrain.origins[after[0], env.terrain_cols[0], :2])
    state = env.curriculum_state_dict()
    other = _env(2, terrain={"num_rows": 4, "num_cols": 6}, randomization=NO_PUSH)
    other.load_curriculum_state_dict(state)
    assert torch.equal(other.terrain_levels, after)


def _pool_geometry(env, sim):
    model = env.sim.env_model(sim)
    pool = env.terrain.pool_ids(model)[0]
    return model.geom_pos[pool], model.geom_size[pool]


def test_every_simulation_holds_its_tiles_geometry_after_resets_that_move_or_keep_it():
    env = _env(3, terrain={"num_rows": 4, "num_cols": 6}, randomization=NO_PUSH,
               curriculum={"max_init_level": 2})
    env.reset()
    mask = torch.tensor([[True], [True], [False]])
    for walk in (15.0, 0.0, 0.0):  # promote env 0 and demote env 1; then keep or demote them
        env.step(_zero_action(env))
        env.sim.qpos[0, 0] += walk
        before = env.terrain_levels
        env.reset(TensorDict({"_reset": mask}, batch_size=[3]))
        assert env.terrain_levels[0] != before[0] or walk == 0.0
        for sim in range(3):
            fields = env.terrain.tile_model_fields(env.terrain_levels[sim : sim + 1], env.terrain_cols[sim : sim + 1])
            pos, size = _pool_geometry(env, sim)
            assert (pos == fields["geom_pos"][0]).all() and (size == fields["geom_size"][0]).all()


def test_partial_reset_leaves_other_envs_untouched(env):
    env.reset()
    for _ in range(3):
        env.step(env.rand_step(TensorDict(batch_size=env.batch_size)))
    qpos = env.sim.qpos.clone()
    mask = torch.tensor([False, True, False, False])[:, None]
    out = env.reset(TensorDict({"_reset": mask}, batch_size=env.batch_size))
    assert torch.equal(env.sim.qpos[[0, 2, 3]], qpos[[0, 2, 3]])
    assert not torch.equal(env.sim.qpos[1], qpos[1])
    assert (out["proprio", "last_action"][1] == 0).all()


def _rollout_states(nan_env: int | None, steps=20):
    env = _env(3, randomization=NO_PUSH)
    env.reset()
    gen = torch.Generator().manual_seed(1)
    states = []
    for t in range(steps):
        action = torch.randn(3, go2.NUM_JOINTS, generator=gen)
        if nan_env is not None and t == 5:
            action[nan_env, 3] = float("nan")
        out = env.step(TensorDict({"action": action}, batch_size=[3]))["next"]
        states.append(env.sim.qpos.clone())
        if t == 5 and nan_env is not None:
            assert out["terminated"].squeeze(-1).tolist() == [i == nan_env for i in range(3)]
            assert torch.isfinite(out["proprio", "joint_pos"]).all()
    return torch.stack(states), env


def test_nan_action_terminates_its_env_and_leaves_others_bitwise_identical():
    clean, _ = _rollout_states(None)
    dirty, env = _rollout_states(1)
    assert torch.equal(clean[:, [0, 2]], dirty[:, [0, 2]])
    assert env.num_diverged == 1


def test_seeded_rollouts_repeat_exactly():
    def run(seed):
        env = _env(3, seed=seed)
        env.set_seed(seed)
        torch.manual_seed(seed)
        return env.rollout(15, break_when_any_done=False)

    a, b, c = run(3), run(3), run(4)
    assert (a == b).all()
    assert not torch.equal(a["next", "priv_phys"], c["next", "priv_phys"])


def test_priv_phys_reports_the_values_written_to_the_model(env):
    env.reset()
    td = env.rollout(1)
    phys = td["next", layout.PRIV_PHYS_KEY][:, 0]
    # The one friction of e_phys is that of every robot collision geom, not only the feet's.
    friction = env.sim.model_field("geom_friction")[:, env.indices.collision_geoms, 0]
    torch.testing.assert_close(phys[:, 4:5].double().expand_as(friction), friction, rtol=1e-6, atol=1e-6)
    mass = env.sim.model_field("body_mass")[:, env.indices.base_body]
    torch.testing.assert_close(phys[:, 3].double() + go2.BASE_MASS, mass, rtol=1e-6, atol=1e-5)
    gain = env.sim.model_field("actuator_gainprm")[:, env.indices.actuators, 0]
    # motor strengths are reported centred at 0, as EP's priv_latent (motor_strength - 1)
    torch.testing.assert_close((phys[:, 5:17].double() + 1.0) * go2.KP, gain, rtol=1e-5, atol=1e-5)
    assert phys[:, 5:29].abs().max() <= 0.2 + 1e-6


def test_wrong_action_shape_or_dtype_raises_naming_the_spec(env):
    with pytest.raises(ValueError, match=r"shape \(4, 12\), dtype torch.float32"):
        env.step(TensorDict({"action": torch.zeros(4, 11)}, batch_size=[4]))
    with pytest.raises(ValueError, match="action spec"):
        env.step(TensorDict({"action": torch.zeros(4, 12, dtype=torch.float64)}, batch_size=[4]))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"episode_length_s": -1.0}, "episode_length_s"),
        ({"rewards": {"not_a_term": 1.0}}, "not_a_term"),
        ({"randomization": {"friction": (2.0, 1.0)}}, "randomization.friction"),
        ({"randomization": {"frction": (1.0, 1.0)}}, "frction"),
        ({"terrain": {"num_rows": 0}}, "num_rows"),
        ({"curriculum": {"max_level": 3}}, "max_level"),
        ({"backend": "warp"}, "backend"),
        ({"obs_refresh_steps": 0}, "obs_refresh_steps"),
        ({"seed": -1}, "seed"),
        ({"device": "gpu"}, "device"),
    ],
)
def test_invalid_config_raises_config_error_naming_the_field(kwargs, field):
    kwargs = {"num_envs": 2, "terrain": SMALL_GRID, **kwargs}
    with pytest.raises(ConfigError, match=field):  # a ValueError, printed as one line by the recipes
        ParkourEnv(**kwargs)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks a machine without CUDA")
def test_cuda_on_a_machine_without_it_names_the_device_setting():
    with pytest.raises(ConfigError, match=r"^device='cuda' but CUDA is not available on this machine"):
        ParkourEnv(num_envs=2, terrain=SMALL_GRID, device="cuda")


def test_a_step_without_an_action_names_the_missing_entry(env):
    env.reset()
    with pytest.raises(ConfigError, match=r"needs an 'action' entry \(shape \(4, 12\), dtype torch.float32\)"):
        env.step(TensorDict({}, batch_size=[4]))


def test_unseeded_envs_draw_fresh_seeds_and_seeded_ones_repeat():
    a, b = (ParkourEnv(num_envs=4, terrain=SMALL_GRID, num_threads=1) for _ in range(2))
    assert a.initial_seed != b.initial_seed
    phys_a = a.reset()["priv_phys"]
    assert not torch.equal(phys_a, b.reset()["priv_phys"])
    again = ParkourEnv(num_envs=4, terrain=SMALL_GRID, num_threads=1, seed=a.initial_seed)
    assert torch.equal(again.reset()["priv_phys"], phys_a)  # the drawn seed reproduces the env


def test_action_delay_applies_the_previous_action():
    env = _env(2, terrain=FLAT_GRID, randomization=NO_PUSH, action_delay=True)
    env.reset()
    default = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64)
    ones = TensorDict({"action": torch.ones(2, go2.NUM_JOINTS)}, batch_size=[2])
    env.step(ones)
    torch.testing.assert_close(env.sim.ctrl[:, :12], default.expand(2, -1))  # still the reset's zero action
    env.step(_zero_action(env))
    torch.testing.assert_close(env.sim.ctrl[:, :12], (default + go2.ACTION_SCALE).expand(2, -1))


def test_pushes_set_the_base_xy_velocity_at_the_interval():
    env = _env(2, terrain=FLAT_GRID, randomization={"push_interval_s": 0.04, "push_vel_xy": 0.5}, reset_joint_noise=None)
    env.reset()
    env.step(_zero_action(env))
    quiet = env.sim.qvel[:, :2].abs().max().item()
    env.step(_zero_action(env))  # second step: 0.04 s, the push
    pushed = env.sim.qvel[:, :2]
    assert quiet < 0.2 and pushed.abs().max().item() <= 0.5
    assert not torch.allclose(pushed[0], pushed[1])  # per-env random pushes


def test_partial_reset_merge_equals_envbase_merge():
    # ParkourEnv merges a partial reset's output without EnvBase's masked where; the
    # auto-reset rollout (observations, dones, the zero-padded last action) must be
    # exactly what EnvBase's own merge gives.
    from torchrl.envs import EnvBase

    def run(own_merge: bool):
        env = _env(8)
        if not own_merge:
            env._reset_proc_data = lambda td, td_reset: EnvBase._reset_proc_data(env, td, td_reset)
        gen = torch.Generator().manual_seed(0)
        td, steps, resets = env.reset(), [], 0
        for _ in range(70):
            td.set("action", (2 * torch.rand(8, go2.NUM_JOINTS, generator=gen) - 1) * go2.ACTION_CLIP)
            td, nxt = env.step_and_maybe_reset(td)
            resets += int(td["next", "done"].any())
            steps += [td.clone(), nxt.clone()]
            td = nxt
        return steps, resets

    ours, resets = run(True)
    theirs, _ = run(False)
    assert resets > 0  # random actions topple robots within the run
    for a, b in zip(ours, theirs):
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        assert (a == b).all()


def test_subtree_masses_follow_the_randomised_base_mass_after_partial_resets():
    import numpy as np

    env = _env(4, randomization={"added_mass": (0.0, 3.0)})
    env.reset()
    env.reset(TensorDict({"_reset": torch.tensor([[True], [False], [True], [False]])}, batch_size=env.batch_size))
    subtree = subtree_masses(env.sim, env.indices.base_body)
    added = env.episode.priv_phys[:, 3].double().numpy()
    np.testing.assert_allclose(subtree, go2.BASE_MASS + added + (subtree[0] - go2.BASE_MASS - added[0]), rtol=1e-6)
    fixed = _env(2, randomization={"added_mass": (1.0, 1.0), "com_offset": (0.0, 0.0)})
    fixed.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=fixed.batch_size))
    masses = subtree_masses(fixed.sim, fixed.indices.base_body)
    assert masses[0] == pytest.approx(masses[1]) and masses[0] == pytest.approx(float(fixed.mj_model.body_subtreemass[fixed.indices.base_body]) + 1.0)


@pytest.mark.parametrize("change", ["replace", "drop"])
def test_partial_reset_merge_of_a_changed_input_equals_envbase_merge(change):
    # When an observation leaf of the input is not the view the env handed out (a
    # transform replaced or dropped it), the env must merge as EnvBase does: the kept
    # rows come from the input, not from the env's own buffer.
    from torchrl.envs import EnvBase
    from torchrl.envs.utils import step_mdp

    def run(own_merge: bool):
        env = _env(8)
        if not own_merge:
            env._reset_proc_data = lambda td, td_reset: EnvBase._reset_proc_data(env, td, td_reset)
        gen = torch.Generator().manual_seed(0)
        td, outputs, resets = env.reset(), [], 0
        for _ in range(60):
            td.set("action", (2 * torch.rand(8, go2.NUM_JOINTS, generator=gen) - 1) * go2.ACTION_CLIP)
            td = env.step(td)
            nxt = step_mdp(td, keep_other=True, exclude_action=False)
            if change == "replace":
                nxt.set(layout.HEADING_KEY, nxt.get(layout.HEADING_KEY) + 1.0)
            else:
                nxt.exclude(layout.PRIV_ROBOT_KEY, inplace=True)
            resets += int(nxt["done"].any())
            td = env.maybe_reset(nxt)
            outputs.append(td.clone())
        return outputs, resets

    ours, resets = run(True)
    theirs, _ = run(False)
    assert resets > 0
    for a, b in zip(ours, theirs):
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        assert (a == b).all()


def _random_rollout(env, steps, seed=0):
    """Per step: the step's output, the next input (reset rows fresh), both without the action, and qpos."""
    gen = torch.Generator().manual_seed(seed)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    td = env.reset()
    out = []
    for _ in range(steps):
        td.set("action", low + (high - low) * torch.rand(low.shape, generator=gen))
        step, td = env.step_and_maybe_reset(td)
        out.append((step.exclude("action").clone(), td.exclude("action").clone(), env.sim.qpos.clone()))
    return out


def test_resets_without_a_forward_give_what_a_forward_would():
    # a robot spawned in the air resets without mj_forward; forcing the forward must
    # change neither the trajectories nor the reset observations (contact flags included)
    fast, exact = _env(6, episode_length_s=0.3), _env(6, episode_length_s=0.3)
    assert not fast._forward_on_reset
    exact._forward_on_reset = True
    for (a_step, a_next, a_q), (b_step, b_next, b_q) in zip(_random_rollout(fast, 40), _random_rollout(exact, 40)):
        assert (a_step == b_step).all() and (a_next == b_next).all() and torch.equal(a_q, b_q)
    # re-placing every env from a checkpoint's curriculum state takes the same path
    fast.load_curriculum_state_dict(fast.curriculum_state_dict())
    exact.load_curriculum_state_dict(exact.curriculum_state_dict())
    assert torch.equal(fast._obs_buf, exact._obs_buf)  # the observation the next step's input starts from


def test_reset_rows_from_the_per_tile_cache_equal_fresh_ones():
    # without spawn jitter a reset's observation row is cached per tile and patched with
    # the env's command and e_phys; it must equal the row computed from the state
    kw = dict(terrain={"num_rows": 4, "num_cols": 6}, episode_length_s=0.3, curriculum={"max_init_level": 3})
    cached, fresh = _env(6, **kw), _env(6, **kw)
    assert cached._tile_reset_cache is not None
    fresh._tile_reset_cache = None
    for (a_step, a_next, a_q), (b_step, b_next, b_q) in zip(_random_rollout(cached, 40), _random_rollout(fresh, 40)):
        assert (a_step == b_step).all() and (a_next == b_next).all() and torch.equal(a_q, b_q)
    assert int(cached._tile_reset_cache.known.sum()) > 1  # several tiles were cached
    cached.load_curriculum_state_dict(cached.curriculum_state_dict())
    fresh.load_curriculum_state_dict(fresh.curriculum_state_dict())
    assert torch.equal(cached._obs_buf, fresh._obs_buf)
    assert _env(2, spawn_yaw_range=0.3)._tile_reset_cache is None  # jittered spawns are not cached


def test_rough_spawn_areas_keep_the_forward_on_reset():
    assert _env(2, terrain={**SMALL_GRID, "roughness": 0.2})._forward_on_reset


def test_reset_joint_noise_is_eps_range_clipped_to_the_joint_limits():
    env = _env(64, terrain=FLAT_GRID)
    obs = env.reset()
    q = env.sim.qpos[:, env.indices.joint_qpos]
    offset = q - env._default_q
    low, high = env._spawner.joint_range[:, 0], env._spawner.joint_range[:, 1]
    assert (offset >= -1e-12).all() and (offset <= 0.9 + 1e-12).all()  # EP _reset_dofs: default + u[0, 0.9]
    assert ((q >= low - 1e-12) & (q <= high + 1e-12)).all()
    calf = [2, 5, 8, 11]
    assert torch.isclose(q[:, calf], high[calf]).any()  # the calves' upper limit clips some draws
    assert offset.std(dim=0).min() > 0.05  # every joint varies between envs
    assert torch.equal(obs["proprio", "joint_pos"], (q - env._default_q).float())  # the observation reports it
    quiet = _env(4, terrain=FLAT_GRID, reset_joint_noise=None)
    quiet.reset()
    assert torch.equal(quiet.sim.qpos[:, quiet.indices.joint_qpos], quiet._default_q.expand(4, -1))


def test_robots_reset_with_joint_noise_land_and_stand_under_zero_actions():
    # Measured: 1 robot of 1,008 (16 to 256 envs, 3 seeds) rolled over on landing within 2 s.
    env = _env(64, terrain=FLAT_GRID, randomization={**NO_PUSH, "com_offset": (0.0, 0.0)})
    env.reset()
    td = _zero_action(env)
    fell = torch.zeros(64, dtype=torch.bool)
    for _ in range(int(2.0 / env.dt)):
        fell |= env.step(td)["next", "terminated"].squeeze(-1)
    assert int(fell.sum()) <= 2


def test_scandots_follow_the_base_height_between_refreshes():
    env = _env(2, terrain=FLAT_GRID, obs_refresh_steps=5, reset_joint_noise=None)
    env.reset()
    td = _zero_action(env)
    for _ in range(2):  # steps 1 and 2: no refresh (the robot is still falling onto its feet)
        out = env.step(td)["next"]
    base_z = env.sim.qpos[:, 2:3]
    heights = env.episode.scan_heights
    expected = (base_z - 0.3 - heights).clamp(-1, 1).float()
    torch.testing.assert_close(out["scandots"], expected)
    assert not torch.allclose(out["scandots"], env.reset()["scandots"])  # the base moved since the refresh


def test_command_is_resampled_every_command_resample_s():
    kw = dict(terrain=FLAT_GRID, randomization={**NO_PUSH, "command_vel": (0.3, 0.8)})
    env = _env(32, command_resample_s=0.06, **kw)  # every 3 steps
    env.reset()
    commands = [env.command_vel]
    for _ in range(6):
        env.step(_zero_action(env))
        commands.append(env.command_vel)
    changed = [not torch.equal(a, b) for a, b in zip(commands, commands[1:])]
    assert changed == [False, False, True, False, False, True]
    assert ((commands[-1] >= 0.3) & (commands[-1] <= 0.8)).all()
    fixed = _env(4, command_resample_s=None, **kw)
    fixed.reset()
    first = fixed.command_vel
    for _ in range(6):
        fixed.step(_zero_action(fixed))
    assert torch.equal(fixed.command_vel, first)


def test_random_initial_episode_lengths_spread_the_first_time_outs():
    kw = dict(terrain=FLAT_GRID, randomization={**NO_PUSH, "com_offset": (0.0, 0.0)}, episode_length_s=0.4,
              reset_joint_noise=None)
    env = _env(32, random_initial_episode_length=True, **kw)
    env.reset()
    assert env.episode.episode_step.unique().numel() > 5 and env.episode.episode_step.max() < env.max_episode_steps
    first_done = torch.full((32,), -1)
    td = _zero_action(env)
    for t in range(env.max_episode_steps):
        done = env.step(td)["next", "truncated"].squeeze(-1)
        first_done[(first_done < 0) & done] = t
    assert first_done.unique().numel() > 5  # not in lockstep
    env.reset()
    assert (env.episode.episode_step == 0).all()  # only the first episode starts part-way
    lockstep = _env(8, **kw)
    lockstep.reset()
    assert (lockstep.episode.episode_step == 0).all()


def test_action_delay_can_be_switched_between_steps():
    env = _env(2, terrain=FLAT_GRID)
    env.action_delay = True
    assert env.action_delay
    with pytest.raises(ConfigError, match="action_delay must be a bool, got 1"):
        env.action_delay = 1


def test_set_seed_makes_unseeded_envs_repeat():
    # The README's ParallelEnv recipe: workers built unseeded, then set_seed.
    def run():
        env = ParkourEnv(num_envs=4, terrain=SMALL_GRID, num_threads=1)
        env.set_seed(3)
        torch.manual_seed(0)
        return env.rollout(3, break_when_any_done=False)

    a, b = run(), run()
    assert torch.equal(a["heading"], b["heading"])
    assert (a == b).all()


def test_set_seed_keeps_levels_loaded_before_the_first_step():
    env = _env(6, terrain={"num_rows": 3, "num_cols": 2}, curriculum={"max_init_level": 0})
    state = env.curriculum_state_dict()
    state["rows"] = torch.tensor([0, 1, 2, 0, 1, 2])
    env.load_curriculum_state_dict(state)
    env.set_seed(3)  # unstepped, but these levels were loaded, not drawn by the constructor
    assert env.terrain_levels.tolist() == [0, 1, 2, 0, 1, 2]
