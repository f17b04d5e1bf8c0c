"""mujoco_warp (on the CPU) against mujoco_batch: the same ParkourEnv rollouts, to a stated tolerance.

Why these tolerances. mujoco-warp computes in float32, MuJoCo C in float64. A float32
coordinate of ~55 m (the far tiles of the grid) resolves ~4e-6 m, and the rounding
differences of each substep accumulate roughly linearly while the motion is smooth:
measured on 2026-12-17 (4 envs, 100 policy steps = 2 s), standing differed by at most
5e-5 (m or rad, any qpos entry) and a scripted trot into the boxes by at most 2e-5, so
1e-3 leaves a 20x margin and still catches a wrong field, contact or reset (those
differ by centimetres within a few steps). A fall under random +-4 actions is chaotic:
the two rollouts agreed to 1e-3 for the first 15-86 steps per env, then separated;
there the test compares outcomes (how many episodes ended, and when the first did).

The first mujoco_warp env of a process compiles Warp's kernels (62 s on two cores, 2026-12-17,
then cached on disk by Warp, ``WARP_CACHE_PATH``); later envs in the process reuse them.
"""

from __future__ import annotations

import math

import pytest
import torch

pytest.importorskip("mujoco_warp")

from parkour_torchrl.envs import ParkourEnv  # noqa: E402
from parkour_torchrl.envs.parkour_env import PER_ENV_FIELDS, compose_model  # noqa: E402
from parkour_torchrl.errors import ConfigError  # noqa: E402
from parkour_torchrl.robots import go2  # noqa: E402
from parkour_torchrl.sim.backends import make_backend  # noqa: E402
from parkour_torchrl.terrain import TerrainConfig, TerrainGrid  # noqa: E402

TOLERANCE = 1e-3
NUM_ENVS = 4
# box tiles on four levels: every env stands on its own tile, three of them away from
# the tile the model was compiled at
ENV_KWARGS = dict(num_envs=NUM_ENVS, terrain={"num_rows": 4, "num_cols": 2, "types": ("box",), "weights": (1.0,)},
                  num_threads=1, seed=0, curriculum={"max_init_level": 3})


def scripted_action(kind: str, step: int, generator: torch.Generator) -> torch.Tensor:
    if kind == "stand":
        return torch.zeros(NUM_ENVS, go2.NUM_JOINTS)
    if kind == "fall":
        return 4.0 * (2 * torch.rand(NUM_ENVS, go2.NUM_JOINTS, generator=generator) - 1)
    # a trot at 2 Hz: diagonal legs in phase, thigh and calf a quarter period apart
    phase = 2 * math.pi * 2.0 * step * go2.POLICY_DT
    legs = torch.tensor([0.0, math.pi, math.pi, 0.0])  # FR, FL, RR, RL
    thigh, calf = 1.2 * torch.sin(phase + legs), -1.2 * torch.cos(phase + legs)
    return torch.stack([torch.zeros(4), thigh, calf], -1).reshape(1, -1).expand(NUM_ENVS, -1).clone()


def rollout(env: ParkourEnv, kind: str, steps: int) -> dict[str, torch.Tensor]:
    """qpos (float64), reward and done of ``steps`` policy steps, reset as a collector does."""
    td = env.reset()
    generator = torch.Generator().manual_seed(1)
    qpos, reward, done = [], [], []
    for step in range(steps):
        td["action"] = scripted_action(kind, step, generator)
        out, td = env.step_and_maybe_reset(td)
        qpos.append(env.sim.qpos.double().clone())
        reward.append(out["next", "reward"].flatten())
        done.append(out["next", "done"].flatten())
    return {"qpos": torch.stack(qpos), "reward": torch.stack(reward), "done": torch.stack(done)}


@pytest.fixture(scope="module")
def env_pair():
    return ParkourEnv(backend="mujoco_warp", **ENV_KWARGS), ParkourEnv(backend="mujoco_batch", **ENV_KWARGS)


def first_done(done: torch.Tensor) -> list[int]:
    return [int(d.nonzero()[0]) if d.any() else -1 for d in done.T]


def test_standing_rollout_matches_mujoco_batch(env_pair):
    warp, batch = env_pair
    assert warp.sim.dtype == torch.float32 and batch.sim.dtype == torch.float64
    a, b = rollout(warp, "stand", 25), rollout(batch, "stand", 25)
    assert (a["qpos"] - b["qpos"]).abs().max() < TOLERANCE
    torch.testing.assert_close(a["reward"], b["reward"], atol=1e-4, rtol=1e-3)
    assert torch.equal(a["done"], b["done"])


def test_pool_geoms_of_every_world_sit_on_its_own_tile(env_pair):
    # Warp places world-welded geoms once, at make_data: without the backend re-placing
    # them at reset, the robots off tile (0, 0) fell through their terrain.
    warp, _ = env_pair
    warp.reset()
    pool = torch.as_tensor(warp.terrain.pool_ids(warp.mj_model)[0])
    assert len(set(warp.terrain_levels.tolist())) > 1
    torch.testing.assert_close(warp.sim.geom_xpos[:, pool], warp.sim.model_field("geom_pos")[:, pool])
    for env_id in range(NUM_ENVS):
        moved = warp.sim.env_model(env_id).geom_pos[pool.numpy()]
        torch.testing.assert_close(torch.as_tensor(moved, dtype=torch.float32), warp.sim.geom_xpos[env_id, pool])


def test_non_finite_world_is_reported_diverged_and_reset_restores_it(env_pair):
    warp, _ = env_pair
    warp.reset()
    sim = warp.sim
    before = sim.qpos.clone()
    sim.qvel[2, 0] = float("nan")
    diverged = sim.step(go2.DECIMATION)
    assert diverged.tolist() == [False, False, True, False]
    assert torch.isfinite(sim.qpos[[0, 1, 3]]).all() and not torch.equal(before[[0, 1, 3]], sim.qpos[[0, 1, 3]])
    sim.reset(torch.tensor([2]))
    torch.testing.assert_close(sim.qpos[2], torch.as_tensor(warp.mj_model.qpos0, dtype=torch.float32))
    assert (sim.qvel[2] == 0).all()
    warp.reset()
    assert not sim.step(go2.DECIMATION).any()


def test_per_env_fields_are_declared_up_front(env_pair):
    warp, _ = env_pair
    assert not warp.sim.has_model_field("bvh_aabb")  # MuJoCo C's midphase; Warp has its own broadphase
    with pytest.raises(ValueError, match="per_env_fields"):
        warp.sim.model_field("geom_margin")
    with pytest.raises(ValueError, match="not batched"):
        make_backend("mujoco_warp", warp.mj_model, 2, per_env_fields=("nbody",), device="cpu")


def test_backend_by_name_errors_name_the_bad_value():
    with pytest.raises(ConfigError, match="mujoco_batch.*mujoco_warp.*'bullet'"):
        ParkourEnv(2, backend="bullet", terrain={"num_rows": 2, "num_cols": 6})
    grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6), seed=0)
    with pytest.raises(ValueError, match="CPU only"):
        make_backend("mujoco_batch", compose_model(grid), 2, device="cuda")


@pytest.mark.parametrize("name", ["mujoco_batch", "mujoco_warp"])
def test_a_backend_instance_is_used_as_given(name):
    grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6), seed=0)
    sim = make_backend(name, compose_model(grid), 3, per_env_fields=PER_ENV_FIELDS, num_threads=1,
                       device="cpu" if name == "mujoco_warp" else None)
    env = ParkourEnv(3, terrain=grid, backend=sim, seed=0)
    assert env.sim is sim and env.backend == name and env.mj_model is sim.model
    assert env.rollout(3)["next", "reward"].shape == (3, 3, 1)
    with pytest.raises(ConfigError, match="holds 3 simulations; num_envs is 4"):
        ParkourEnv(4, terrain=grid, backend=sim)
    bare = make_backend(name, compose_model(grid), 3, num_threads=1, device="cpu" if name == "mujoco_warp" else None)
    if name == "mujoco_warp":  # mujoco.batch expands fields on demand; Warp must be told up front
        with pytest.raises(ConfigError, match="per_env_fields=PER_ENV_FIELDS"):
            ParkourEnv(3, terrain=grid, backend=bare)


# ---------------------------------------------------------------------- 2 s rollouts (~20 s in all)
@pytest.fixture(scope="module")
def long_rollouts():
    cache = {}

    def get(kind):
        # fresh envs: the seed's random stream must be where it starts on both backends
        if kind not in cache:
            cache[kind] = tuple(rollout(ParkourEnv(backend=name, **ENV_KWARGS), kind, 100)
                                for name in ("mujoco_warp", "mujoco_batch"))
        return cache[kind]
    return get


@pytest.mark.parametrize("kind", ["stand", "climb"])
def test_two_second_rollouts_match_to_the_tolerance(long_rollouts, kind):
    a, b = long_rollouts(kind)
    assert (a["qpos"] - b["qpos"]).abs().max() < TOLERANCE
    assert torch.equal(a["done"], b["done"])
    torch.testing.assert_close(a["reward"], b["reward"], atol=1e-3, rtol=1e-2)
    if kind == "climb":  # the trot moved the robots, not only shook them
        assert (a["qpos"][-1, :, :2] - a["qpos"][0, :, :2]).norm(dim=-1).max() > 0.1


def test_falls_agree_until_chaos_and_in_outcome(long_rollouts):
    a, b = long_rollouts("fall")
    assert (a["qpos"][:10] - b["qpos"][:10]).abs().max() < TOLERANCE
    ends_a, ends_b = a["done"].sum(0), b["done"].sum(0)
    assert (ends_a >= 1).all() and (ends_b >= 1).all()  # every robot fell under the random actions
    assert ((ends_a - ends_b).abs() <= 1).all()
    for x, y in zip(first_done(a["done"]), first_done(b["done"])):
        assert abs(x - y) <= 10


def test_on_rough_height_fields_standing_agrees_in_outcome():
    # Height-field contacts differ in kind between the cores (Warp collides the foot
    # spheres with the field's prisms through its convex pipeline): measured 2026-12-17,
    # 40 standing steps on EP's roughness, qpos differed by up to 6e-2 and base heights
    # by up to 1.3 cm, each robot standing on both. So the outcome is compared, not the path.
    kwargs = dict(num_envs=NUM_ENVS, num_threads=1, seed=0, curriculum={"max_init_level": 2}, reset_joint_noise=None,
                  terrain={"num_rows": 3, "num_cols": 2, "types": ("box", "flat"), "weights": (0.5, 0.5),
                           "roughness": (0.02, 0.06)})
    a, b = (rollout(ParkourEnv(backend=name, **kwargs), "stand", 40) for name in ("mujoco_warp", "mujoco_batch"))
    assert not a["done"].any() and not b["done"].any()
    height_a, height_b = a["qpos"][-1, :, 2], b["qpos"][-1, :, 2]
    assert (height_a > 0.2).all() and (height_a - height_b).abs().max() < 0.02
