"""ParkourEnv: a batched TorchRL environment of Go2 parkour on MuJoCo.

One Go2 per environment, each on its own terrain tile (a simulation carries only its
tile's pool of boxes, rewritten when the curriculum moves it), all stepped together by
a :class:`~parkour_torchrl.sim.backends.base.SimBackend` (``mujoco.batch``: C threads,
GIL released). The env composes separate parts, each in its own module:

* robot model: :mod:`parkour_torchrl.robots.go2_model` (PD law as MuJoCo actuators);
* terrain and curriculum: :mod:`parkour_torchrl.terrain`;
* state: :mod:`.state`; observations: :mod:`.observations`; rewards: :mod:`.rewards`;
  terminations: :mod:`.terminations`; goals: :mod:`.goals`; randomisation:
  :mod:`.randomization`.

Observation keys (batch ``[num_envs]``, float32), widths from :mod:`parkour_torchrl.layout`:
``("proprio", c)`` for each proprio component, ``"heading"`` (2), ``"scandots"`` (132),
``"priv_phys"`` (29), ``"priv_robot"`` (9), ``("critic", "proprio")`` (48, noise-free),
``("reward_terms", term)`` (1 each) and ``"episode_distance"`` (1); with ``depth_camera``
also ``"depth"`` (1, 120, 160); with ``diagnostics`` also ``"diagnostics"``, the simulator's
per-step quantities that evaluation reads (:mod:`.diagnostics`). The env itself adds
no observation noise: the noise of paper Table II is a transform on the actor's keys,
which leaves ``("critic", "proprio")`` clean.
"""

from __future__ import annotations

import contextlib
import math
import os
from typing import Any, Iterator, Mapping, Sequence

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from parkour_torchrl import layout
from parkour_torchrl.envs import observations as obs_fns
from parkour_torchrl.envs.config import ParkourEnvConfig
from parkour_torchrl.envs.diagnostics import DIAGNOSTICS_KEY, diagnostics_spec, diagnostics_tensordict
from parkour_torchrl.envs.goals import GoalTracker
from parkour_torchrl.envs.packed_obs import PackedLayout, TileResetCache, merge_partial_reset
from parkour_torchrl.envs.randomization import RandomizationWriter, sample_randomization
from parkour_torchrl.envs.rewards import RewardTerm, feet_edge_min_level
from parkour_torchrl.envs.state import StateReader
from parkour_torchrl.envs.step_math import StepMath
from parkour_torchrl.envs.terminations import TerminationTerm
from parkour_torchrl.envs.terms import context_inputs
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices, go2_spec
from parkour_torchrl.sensors.depth_camera import DepthCamera
from parkour_torchrl.sim.backends import SimBackend, make_backend
from parkour_torchrl.sim.ops import index_as_slice, yaw_to_quat
from parkour_torchrl.terrain import NUM_GOALS, TILE_FIELDS, Curriculum, TerrainConfig, TerrainGrid

#: The MjModel fields every simulation holds its own copy of: its tile's pool geometry
#: and the randomised physics.
PER_ENV_FIELDS: tuple[str, ...] = TILE_FIELDS + RandomizationWriter.FIELDS
def _fresh_seed() -> int:
    # OS entropy, not torch's global RNG: ParallelEnv workers are fresh processes whose
    # global RNG starts from the same default seed.
    return int.from_bytes(os.urandom(8), "little") >> 1


@contextlib.contextmanager
def _torch_threads(num: int | None) -> Iterator[None]:
    """Run the block with ``num`` intra-op torch threads, restoring the caller's count.

    The env's tensor ops are tiny (num_envs x 12 or so): intra-op parallelism only adds
    synchronisation, and with the simulation threads and other processes on the same
    few cores a parallel region can cost milliseconds (measured: a 256-env step spent
    ~90 ms outside the physics with 2 torch threads, ~30 ms with 1).
    """
    if num is None:
        yield
        return
    previous = torch.get_num_threads()
    if previous == num:
        yield
        return
    torch.set_num_threads(num)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def compose_model(terrain: TerrainGrid, robot_mjcf: str | None = None) -> mujoco.MjModel:
    """The MuJoCo model a :class:`ParkourEnv` steps: the Go2 and one tile's pool of ``terrain``.

    Build a backend over it to pass one to ``ParkourEnv(backend=...)`` yourself.

    Examples:
        >>> from parkour_torchrl.sim.backends import make_backend
        >>> grid = TerrainGrid(TerrainConfig(num_rows=2, num_cols=6), seed=0)
        >>> sim = make_backend("mujoco_batch", compose_model(grid), 4, per_env_fields=PER_ENV_FIELDS, num_threads=1)
        >>> env = ParkourEnv(4, terrain=grid, backend=sim, seed=0)
        >>> env.sim is sim
        True
    """
    spec = go2_spec(robot_mjcf)
    terrain.add_to_spec(spec)
    return spec.compile()


def _make_terrain(terrain: TerrainGrid | Mapping | None, seed: int) -> TerrainGrid:
    if isinstance(terrain, TerrainGrid):
        return terrain
    if terrain is None:
        terrain = {}
    if not isinstance(terrain, Mapping):
        raise ConfigError(f"terrain must be a TerrainGrid, a dict of TerrainConfig fields or None, got {type(terrain).__name__}")
    cfg = dict(terrain)
    terrain_seed = cfg.pop("seed", seed)
    for key in ("types", "weights"):
        if key in cfg and cfg[key] is not None:
            cfg[key] = tuple(cfg[key])
    try:
        config = TerrainConfig(**cfg)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"terrain: {error}") from None
    return TerrainGrid(config, seed=int(terrain_seed))


class ParkourEnv(EnvBase):
    """Go2 parkour, ``num_envs`` environments stepped together on MuJoCo.

    Control at 50 Hz: each step applies joint-position targets ``q_default + 0.25 * a``
    (``a`` clipped to +-4.8) through the PD law, which MuJoCo evaluates at each of the 4
    physics substeps of 5 ms. Rewards follow paper Table III (:mod:`.rewards`),
    terminations EP's ``LeggedRobot.check_termination`` (:mod:`.terminations`), goals and
    curriculum EP's (``legged_robot.py``: ``_update_goals``, ``_update_terrain_curriculum``),
    randomisation paper Table II.

    Args:
        num_envs: number of environments.
        config: a :class:`~parkour_torchrl.envs.config.ParkourEnvConfig` (default: its
            defaults); e.g. ``ParkourEnvConfig.paper()``.
        **settings: any field of :class:`~parkour_torchrl.envs.config.ParkourEnvConfig`
            (``terrain``, ``rewards``, ``terminations``, ``randomization``, ``backend``,
            ``device``, ``seed``, ...; documented there), replacing the config's.
        diagnostics: also emit the ``"diagnostics"`` entries (:mod:`.diagnostics`; the
            :attr:`diagnostics` property switches them between steps).

    Raises:
        ConfigError: naming the setting, for an unknown setting or a bad value.

    Attributes:
        mj_model: the compiled :class:`mujoco.MjModel` that is stepped.
        terrain: the :class:`TerrainGrid`.
        config: the :class:`~parkour_torchrl.envs.config.ParkourEnvConfig` it was built from.
        reward_terms: name -> :class:`~parkour_torchrl.envs.rewards.RewardTerm`, in the order
            of ``("reward_terms", name)``; ``reward_scales``: name -> weight.
        termination_terms: name -> :class:`~parkour_torchrl.envs.terminations.TerminationTerm`.
        num_diverged: count of diverged or non-finite simulations so far.
        initial_seed: the seed the env was built with (drawn from the OS for ``seed=None``;
            the workers of a ``ParallelEnv`` built without ``set_seed`` differ). An unseeded
            env's terrain is seed 0's (``terrain={"seed": s}`` picks another), and
            ``set_seed(s)`` before the first step also draws the initial levels again: envs
            built unseeded then seeded repeat each other.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = ParkourEnv(num_envs=4, terrain={"num_rows": 2, "num_cols": 6}, num_threads=1, seed=0)
        >>> td = env.rollout(3)
        >>> td["next", "proprio", "joint_pos"].shape
        torch.Size([4, 3, 12])
        >>> sorted(td["next", "reward_terms"].keys())[:3]
        ['action_rate', 'ang_vel_xy', 'collision']
    """

    def __init__(self, num_envs: int | None = None, *, config: ParkourEnvConfig | None = None,
                 diagnostics: bool = False, **settings: Any):
        if num_envs is not None:
            settings["num_envs"] = num_envs
        cfg = ParkourEnvConfig.from_kwargs(config, **settings)  # every check, before anything is built
        self.config = cfg
        num_envs, seed = cfg.num_envs, cfg.seed
        self.torch_threads = cfg.torch_threads
        self._reset_joint_noise = cfg.reset_joint_noise
        super().__init__(device=cfg.device, batch_size=torch.Size([num_envs]))
        self.num_envs = num_envs

        self.reward_terms: dict[str, RewardTerm] = dict(cfg.reward_terms)
        self.reward_scales: dict[str, float] = {name: term.weight for name, term in self.reward_terms.items()}
        self.termination_terms: dict[str, TerminationTerm] = dict(cfg.termination_terms)
        # the values the terms declared they read, computed after the physics of every step
        self._context_inputs = context_inputs(self.reward_terms, self.termination_terms)
        self.randomization = cfg.randomization
        self.clip_reward_at_zero = cfg.clip_reward_at_zero
        self.dt = go2.POLICY_DT
        self.max_episode_steps = int(round(cfg.episode_length_s / self.dt))
        self.action_delay = cfg.action_delay
        self._randomize_episode_start = cfg.random_initial_episode_length
        self._command_resample_steps = (None if cfg.command_resample_s is None
                                        else max(1, int(round(cfg.command_resample_s / self.dt))))
        self.obs_refresh_steps = cfg.obs_refresh_steps
        self.spawn_xy_range, self.spawn_yaw_range = float(cfg.spawn_xy_range), float(cfg.spawn_yaw_range)
        device = cfg.device

        self.initial_seed = _fresh_seed() if seed is None else seed
        self._generator = torch.Generator()
        self._generator.manual_seed(self.initial_seed)

        # --- model: robot + one tile's pool of terrain boxes --------------------------
        # The terrain is built once, here: an unseeded env's is seed 0's, not its drawn seed's,
        # so that set_seed (which cannot rebuild the model) makes unseeded envs repeat.
        self.terrain = _make_terrain(cfg.terrain, 0 if seed is None else seed)
        self.sim: SimBackend = self._make_sim(cfg.backend, num_envs, cfg.robot_mjcf, cfg.num_threads, device)
        self.mj_model: mujoco.MjModel = self.sim.model
        self.indices = Go2Indices.from_model(self.mj_model)
        # every per-env tensor lives with the simulation state, in its precision
        self._sim_device, self._dtype = self.sim.device, self.sim.dtype
        if self.terrain.device != self._sim_device:
            self.terrain = self.terrain.to(self._sim_device)
        self._reader = StateReader(self.indices, self._sim_device)
        self._sim_tiles = torch.full((num_envs, 2), -1, dtype=torch.long)  # (row, col) each sim holds
        self._randomizer = RandomizationWriter(self.sim, self.indices)
        # its own generator: drawing camera poses leaves every other draw as without it
        self.depth_camera: DepthCamera | None = None if cfg.depth_camera is None else DepthCamera(
            self.sim, cfg.depth_camera, generator=torch.Generator().manual_seed(self.initial_seed + 2))
        # the frame the policy is shown and the latest capture (shown from the next one on);
        # never handed out themselves, so that a transform writing into an output in place
        # cannot change a later step's frame
        self._depth_shown: torch.Tensor | None = None
        self._depth_last: torch.Tensor | None = None

        # --- curriculum -------------------------------------------------------------
        self.curriculum_enabled = cfg.curriculum is not False
        self.curriculum = Curriculum(self.terrain.num_rows, self.terrain.num_cols,
                                     episode_length_s=float(cfg.episode_length_s), **(cfg.curriculum or {}))
        rows, cols = self.curriculum.initial_levels(num_envs, self._generator)
        self._levels_from_constructor = True  # set_seed may draw them again; loaded levels it keeps
        self._rows, self._cols = rows.long(), cols.long()

        # --- per-env buffers (the simulator's precision and device) ---------------------
        n, f64, dev = num_envs, self._dtype, self._sim_device
        self._default_q = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=f64, device=dev)
        self._act_idx = torch.as_tensor(self.indices.actuators, dtype=torch.long, device=dev)
        self._act_slice = index_as_slice(self.indices.actuators)
        self._jnt_slice = index_as_slice(self.indices.joint_qpos)
        reach_delay_steps = int(round(cfg.goal_reach_delay_s / self.dt))
        self._goals = GoalTracker(n, NUM_GOALS, cfg.goal_reach_radius, reach_delay_steps, dtype=f64, device=dev)
        self._action = torch.zeros(n, go2.NUM_JOINTS, device=dev)
        self._last_action = torch.zeros(n, go2.NUM_JOINTS, device=dev)
        self._last_joint_vel = torch.zeros(n, go2.NUM_JOINTS, dtype=f64, device=dev)
        self._last_torque = torch.zeros(n, go2.NUM_JOINTS, dtype=f64, device=dev)
        self._last_contact = torch.zeros(n, 4, dtype=torch.bool, device=dev)
        self._episode_step = torch.zeros(n, dtype=torch.long, device=dev)
        self._stepped = torch.zeros(n, dtype=torch.bool, device=dev)  # stepped since placed: the curriculum may judge it
        # ground under the scandots, at the last refresh
        self._scan_heights = torch.zeros(n, layout.SCANDOTS_DIM, dtype=f64, device=dev)
        self._spawn = torch.zeros(n, 3, dtype=f64, device=dev)
        self._command_vel = torch.zeros(n, dtype=f64, device=dev)
        self._priv_phys = torch.zeros(n, layout.PRIV_PHYS_DIM, device=dev)
        self._priv_phys_center = obs_fns.priv_phys_center()
        joint_ids = [self.mj_model.jnt_qposadr.tolist().index(int(a)) for a in self.indices.joint_qpos]
        self._joint_range = torch.as_tensor(self.mj_model.jnt_range[joint_ids], dtype=f64, device=dev)  # (12, 2)
        self._is_flat = torch.zeros(n, dtype=torch.bool, device=dev)
        self._level = torch.zeros(n, dtype=torch.long, device=dev)  # self._rows where the step's math runs
        self._tile_index = torch.zeros(n, dtype=torch.long, device=dev)  # row * num_cols + col, the same
        self._scan_offsets = obs_fns.scandot_offsets(f64).to(dev)
        # everything a step computes after the physics, for all envs at once
        self._step_math_kwargs = dict(
            termination_terms=self.termination_terms, dtype=f64, device=dev, max_episode_steps=self.max_episode_steps,
            reach_radius=cfg.goal_reach_radius, reach_delay_steps=reach_delay_steps,
            termination_penalty=float(cfg.termination_penalty),
            feet_edge_min_level=feet_edge_min_level(cfg.feet_edge_min_difficulty, self.terrain.num_rows))
        self._step_math = self._make_step_math(cfg.compile_step_math)
        self._global_step = 0
        self._push_steps = None
        if self.randomization.push_interval_s is not None:
            self._push_steps = max(1, int(round(self.randomization.push_interval_s / self.dt)))
        # draws made every step (command resampling, pushes) come from a generator where
        # the simulation lives: a host draw copied per step would wait for the GPU
        self._step_generator = torch.Generator(device=dev)
        self._step_generator.manual_seed(self.initial_seed + 1)
        self._diverged_count = torch.zeros((), dtype=torch.long, device=dev)  # read only by num_diverged
        self._obs_buf: torch.Tensor | None = None
        self._handed_out: dict | None = None
        self._merge_source: dict | None = None
        self._done_keys = ("done", "terminated", "truncated")

        self._make_specs()
        self._diagnostics = False
        self.diagnostics = diagnostics
        self._make_obs_layout()
        self._forward_on_reset = True
        self._place(torch.arange(n), update_levels=False)
        self._forward_on_reset = self._spawn_touches_ground()
        self._obs_buf = self._observe_all()
        # Without spawn jitter and without a forward, every reset on a tile starts from
        # the same state, so its observation row differs between resets only in the
        # sampled command and e_phys: the row is computed once per tile and patched
        # (measured at 256 envs, ~6 resets a step: 1.06 -> 0.20 ms a step).
        # The reset joint noise is patched in like the command (only the joint_pos columns
        # depend on it, the contacts being off in the air).
        deterministic_spawn = self.spawn_xy_range == 0 and self.spawn_yaw_range == 0
        self._tile_reset_cache: TileResetCache | None = None
        if deterministic_spawn and not self._forward_on_reset:
            self._tile_reset_cache = TileResetCache(self.terrain.num_rows * self.terrain.num_cols, self._obs_width,
                                                    f64, dev)

    def _make_sim(self, backend: str | SimBackend, num_envs: int, robot_mjcf: str | None, num_threads: int,
                  device: torch.device) -> SimBackend:
        if isinstance(backend, SimBackend):
            if backend.num_envs != num_envs:
                raise ConfigError(f"backend holds {backend.num_envs} simulations; num_envs is {num_envs}")
            try:
                self.terrain.pool_ids(backend.model)
                for name in PER_ENV_FIELDS:
                    if backend.has_model_field(name):
                        backend.model_field(name)
            except ValueError as error:
                raise ConfigError(f"backend instance: {error} (build it over compose_model(terrain) "
                                  f"with per_env_fields=PER_ENV_FIELDS)") from None
            return backend
        model = compose_model(self.terrain, robot_mjcf)
        sim_device = None if backend == "mujoco_batch" else device
        buffers = {} if backend == "mujoco_batch" else {"nconmax": self.config.nconmax, "njmax": self.config.njmax}
        try:
            return make_backend(backend, model, num_envs, per_env_fields=PER_ENV_FIELDS, num_threads=num_threads,
                                device=sim_device, **buffers)
        except ValueError as error:
            raise ConfigError(str(error)) from None

    @property
    def backend(self) -> str:
        """The name of the simulator backend (``sim.name``)."""
        return self.sim.name

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        n = self.batch_size
        f32 = torch.float32

        def vec(width: int) -> Unbounded:
            return Unbounded(shape=(*n, width), dtype=f32, device=self.device)

        proprio = Composite({c: vec(w) for c, w in layout.PROPRIO_DIMS.items()}, shape=n, device=self.device)
        self.observation_spec = Composite(
            {
                layout.PROPRIO_KEY: proprio,
                layout.HEADING_KEY: vec(layout.HEADING_DIM),
                layout.SCANDOTS_KEY: Bounded(-1.0, 1.0, shape=(*n, layout.SCANDOTS_DIM), dtype=f32, device=self.device),
                layout.PRIV_PHYS_KEY: vec(layout.PRIV_PHYS_DIM),
                layout.PRIV_ROBOT_KEY: vec(layout.PRIV_ROBOT_DIM),
                "critic": Composite({"proprio": vec(layout.PROPRIO_DIM)}, shape=n, device=self.device),
                layout.REWARD_TERMS_KEY: Composite({t: vec(1) for t in self.reward_scales}, shape=n, device=self.device),
                "episode_distance": vec(1),
            },
            shape=n,
            device=self.device,
        )
        if self.depth_camera is not None:
            self.observation_spec[layout.DEPTH_KEY] = Bounded(
                0.0, self.depth_camera.config.far, shape=(*n, *self.depth_camera.image_shape), dtype=f32,
                device=self.device)
        self.action_spec = Bounded(-go2.ACTION_CLIP, go2.ACTION_CLIP, shape=(*n, go2.NUM_JOINTS), dtype=f32, device=self.device)
        self.reward_spec = Unbounded(shape=(*n, 1), dtype=f32, device=self.device)
        self.done_spec = Composite(
            {k: Bounded(0, 1, shape=(*n, 1), dtype=torch.bool, device=self.device) for k in ("done", "terminated", "truncated")},
            shape=n, device=self.device,
        )

    # ------------------------------------------------------------------ public info
    @property
    def action_delay(self) -> bool:
        """Whether each step applies the previous step's action (settable between steps)."""
        return self._action_delay

    @action_delay.setter
    def action_delay(self, value: bool) -> None:
        if not isinstance(value, bool):
            raise ConfigError(f"action_delay must be a bool, got {value!r}")
        self._action_delay = value

    @property
    def num_diverged(self) -> int:
        """Count of diverged or non-finite simulations (and non-finite actions) so far."""
        return int(self._diverged_count)

    @num_diverged.setter
    def num_diverged(self, value: int) -> None:
        self._diverged_count.fill_(int(value))

    @property
    def terrain_levels(self) -> torch.Tensor:
        """(num_envs,) long, the terrain row (difficulty level) of each env."""
        return self._rows.clone()

    @property
    def terrain_cols(self) -> torch.Tensor:
        """(num_envs,) long, the terrain column (type) of each env."""
        return self._cols.clone()

    @property
    def goal_index(self) -> torch.Tensor:
        """(num_envs,) long, the active goal of each env (8 once all are passed)."""
        return self._goals.goal_index.clone()

    @property
    def command_vel(self) -> torch.Tensor:
        """(num_envs,) the forward-velocity command of each env."""
        return self._command_vel.clone()

    def curriculum_state_dict(self) -> dict:
        """Levels and curriculum counters, to resume training where it stopped."""
        return {"rows": self._rows.clone(), "cols": self._cols.clone(), "curriculum": self.curriculum.state_dict(),
                "num_diverged": self.num_diverged}

    def load_curriculum_state_dict(self, state: Mapping) -> None:
        """Restore :meth:`curriculum_state_dict`; every env is re-placed on its restored tile.

        Raises:
            ValueError: if the number of envs or the grid size differ.
        """
        rows, cols = torch.as_tensor(state["rows"]).long(), torch.as_tensor(state["cols"]).long()
        if rows.shape != (self.num_envs,) or cols.shape != (self.num_envs,):
            raise ConfigError(f"curriculum state holds {tuple(rows.shape)} levels; this env has num_envs={self.num_envs}")
        self.curriculum.load_state_dict(state["curriculum"])
        if rows.max() >= self.terrain.num_rows or cols.max() >= self.terrain.num_cols:
            raise ConfigError("curriculum state levels lie outside this env's terrain grid")
        self._rows, self._cols = rows.clone(), cols.clone()
        self._levels_from_constructor = False
        self.num_diverged = int(state.get("num_diverged", self.num_diverged))
        self._place(torch.arange(self.num_envs), update_levels=False)
        self._obs_buf = self._observe_placed(torch.arange(self.num_envs, device=self._sim_device))

    # ------------------------------------------------------------------ reset
    def _place(self, env_ids: torch.Tensor, update_levels: bool) -> None:
        """Move ``env_ids`` to their (possibly promoted) tiles and re-spawn them."""
        if env_ids.numel() == 0:
            return
        gen = self._generator
        k = env_ids.numel()
        # env_ids, rows and cols stay on the CPU (the curriculum's and the tiles'
        # bookkeeping); ids index the per-env tensors where the simulation lives.
        ids = env_ids.to(self._sim_device)
        if update_levels and self.curriculum_enabled:
            walked = self._stepped[ids].cpu()  # envs reset before moving keep their level
            if walked.any():
                moved = env_ids[walked]
                on_sim = ids[walked.to(self._sim_device)]
                distance = (self.sim.qpos[on_sim, :2] - self._spawn[on_sim, :2]).norm(dim=-1)
                distance = torch.nan_to_num(distance, nan=0.0)
                self._rows[moved] = self.curriculum.update(self._rows[moved], distance.float().cpu(),
                                                           self._command_vel[on_sim].float().cpu(), gen)
        rows, cols = self._rows[env_ids], self._cols[env_ids]
        self._write_tiles(env_ids, rows, cols)
        self._tile_index[ids] = (rows * self.terrain.num_cols + cols).to(self._sim_device)
        params = sample_randomization(k, self.randomization, gen)
        stale_constants = self._randomizer.write(ids, params, refresh=False)
        self._command_vel[ids] = params["command_vel"].to(self._command_vel)
        self._priv_phys[ids] = (params["priv_phys"] - self._priv_phys_center).float().to(self._sim_device)
        self._is_flat[ids] = self.terrain.is_flat[rows, cols].to(self._sim_device)
        self._level[ids] = rows.to(self._sim_device)

        self.sim.reset(ids)
        # drawn on the CPU in float64 whatever the backend, so that a seed gives the same
        # episodes on every backend (up to its precision)
        spawn = self.terrain.origins[rows, cols].to(device="cpu", dtype=torch.float64)
        if self.spawn_xy_range > 0:
            spawn[:, :2] += (2 * torch.rand(k, 2, generator=gen, dtype=torch.float64) - 1) * self.spawn_xy_range
        yaw = (2 * torch.rand(k, generator=gen, dtype=torch.float64) - 1) * self.spawn_yaw_range
        spawn, yaw = spawn.to(self._default_q), yaw.to(self._default_q)
        i = self.indices
        qpos = self.sim.qpos
        qpos[ids, i.base_qpos : i.base_qpos + 3] = spawn + torch.tensor([0.0, 0.0, go2.SPAWN_HEIGHT]).to(spawn)
        qpos[ids, i.base_qpos + 3 : i.base_qpos + 7] = yaw_to_quat(yaw)
        joints = self._reset_joint_positions(k)
        if self._jnt_slice is not None:
            qpos[ids, self._jnt_slice] = joints
        else:
            qpos[ids[:, None], torch.as_tensor(i.joint_qpos, dtype=torch.long, device=self._sim_device)] = joints
        # sim.reset zeroed the velocities
        if self._act_slice is not None:
            self.sim.ctrl[ids, self._act_slice] = self._default_q
        else:
            self.sim.ctrl[ids[:, None], self._act_idx] = self._default_q
        # set_const here, right before the forward when there is one: the simulation
        # threads sleep between calls and each wake-up costs ~0.3 ms (measured: forward
        # of 6 sims 0.08 ms right after another call, 0.4 ms after 1 ms of Python).
        # Deferring it to the start of the next step measured slower (a median ~3% a step).
        if stale_constants.numel():
            self.sim.refresh_constants(stale_constants)
        if self._forward_on_reset:
            self.sim.forward(ids)
        self._spawn[ids] = spawn

        self._goals.reset(ids, self.terrain.goals[rows, cols])
        # index_fill_: a scalar written through x[ids] = 0 goes through index_put_'s
        # broadcasting path, about twice the cost
        for buffer in (self._action, self._last_action, self._last_joint_vel, self._last_torque, self._last_contact,
                       self._episode_step, self._stepped):
            buffer.index_fill_(0, ids, 0)
        if self.depth_camera is not None:
            self._capture_placed(ids)

    def _capture_placed(self, env_ids: torch.Tensor) -> None:
        """New camera poses for ``env_ids`` and their first frame, both shown and kept as the latest capture."""
        self.depth_camera.reset(env_ids)
        everyone = env_ids.numel() == self.num_envs
        image = self.depth_camera.render(None if everyone else env_ids)
        if everyone:
            self._depth_shown, self._depth_last = image, image.clone()
        else:
            self._depth_shown[env_ids] = image
            self._depth_last[env_ids] = image

    def _reset_joint_positions(self, k: int) -> torch.Tensor:
        """(k, 12) joint positions of robots being reset: the default pose plus EP's reset noise."""
        if self._reset_joint_noise is None:
            return self._default_q.expand(k, -1)
        low, high = self._reset_joint_noise
        noise = torch.rand(k, go2.NUM_JOINTS, generator=self._generator, dtype=torch.float64) * (high - low) + low
        return (self._default_q + noise.to(self._default_q)).clamp(self._joint_range[:, 0], self._joint_range[:, 1])

    def _lowest_foot_below_base(self) -> float:
        """How far the lowest foot centre can sit below the base at spawn (m), over the reset joint noise.

        Each foot depends only on its leg's three joints, so a grid over the noise box
        (5 values a joint, clipped to the ranges as the reset clips them), all legs at
        once, bounds it: 125 kinematics passes of the bare model, at construction.
        """
        data = mujoco.MjData(self.mj_model)
        base = self.indices.base_qpos
        data.qpos[base : base + 7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        default_q = torch.tensor(go2.DEFAULT_JOINT_POS_VEC, dtype=torch.float64)
        joint_range = self._joint_range.to(device="cpu", dtype=torch.float64)
        if self._reset_joint_noise is None:
            grid = default_q[None, :]
        else:
            low, high = self._reset_joint_noise
            values = torch.linspace(low, high, 5, dtype=torch.float64)
            combos = torch.cartesian_prod(values, values, values)  # (125, 3): one (hip, thigh, calf) each
            grid = default_q + combos.repeat(1, go2.NUM_JOINTS // 3)  # joint order: leg-major, hip/thigh/calf
        grid = grid.clamp(joint_range[:, 0], joint_range[:, 1])
        feet = list(self.indices.foot_geoms)
        lowest = math.inf
        for q in grid.tolist():
            data.qpos[self.indices.joint_qpos] = q
            mujoco.mj_kinematics(self.mj_model, data)
            lowest = min(lowest, float(data.geom_xpos[feet, 2].min()))
        return -lowest

    def _spawn_touches_ground(self, margin: float = 0.02) -> bool:
        """Whether a robot spawned on any tile may touch the ground before its first step.

        A reset needs ``mj_forward`` only for the contact sensors: everything else the
        reset observation reads is the state just written. A robot spawned in the air
        has no contact, so its reset skips the forward (the next step recomputes every
        derived quantity). Here the lowest reach of the feet at spawn, over every
        joint position the reset noise can draw, is compared with the highest ground of
        every tile's spawn area.
        """
        radius = float(self.mj_model.geom_size[list(self.indices.foot_geoms), 0].max())
        # The feet's lowest reach over the reset joint noise (the robots just placed show
        # one draw of it), under a base spawned go2.SPAWN_HEIGHT above the tile origin.
        clearance = go2.SPAWN_HEIGHT - self._lowest_foot_below_base() - radius
        half = 0.5 + self.spawn_xy_range  # the robot's footprint around the spawn point, and the jitter
        offsets = torch.linspace(-half, half, 11)
        square = torch.stack(torch.meshgrid(offsets, offsets, indexing="ij"), -1).reshape(-1, 2)
        origins = self.terrain.origins.reshape(-1, 3).float()
        ground = self.terrain.height_at(origins[:, None, :2] + square.to(origins.device))
        relief = float((ground - origins[:, None, 2]).max())
        return clearance <= relief + margin

    # The public entry points only wrap TorchRL's own in the torch thread setting, so
    # that TorchRL's per-step bookkeeping (done checks, the partial-reset merge) runs
    # single-threaded too; their behaviour is EnvBase's.
    def step(self, tensordict: TensorDictBase) -> TensorDictBase:
        with _torch_threads(self.torch_threads):
            return super().step(tensordict)

    def reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        with _torch_threads(self.torch_threads):
            return super().reset(tensordict, **kwargs)

    def step_and_maybe_reset(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        with _torch_threads(self.torch_threads):
            return super().step_and_maybe_reset(tensordict)

    def render(self, env_ids: int | Sequence[int] = 0, *, width: int = 480, height: int = 360,
               distance: float = 2.0, azimuth: float = 20.0, elevation: float = -20.0) -> np.ndarray:
        """An RGB frame of the chosen envs from a chase camera, side by side (:class:`~parkour_torchrl.envs.render.ChaseCamera`).

        What TorchRL's ``PixelRenderTransform`` calls (its keyword arguments reach this
        method), so that ``VideoRecorder`` and the loggers can record the env.

        Args:
            env_ids: the env, or envs, to film.
            width, height: the frame of one env in pixels.
            distance, azimuth, elevation: the camera, as for ``ChaseCamera``.

        Returns:
            ``(height, width * len(env_ids), 3)`` uint8.

        Examples:
            >>> import glob, tempfile, torch
            >>> from torchrl.envs import Compose, TransformedEnv
            >>> from torchrl.record import PixelRenderTransform, VideoRecorder
            >>> from torchrl.record.loggers import CSVLogger
            >>> flat = {"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]}
            >>> logger = CSVLogger("demo", log_dir=tempfile.mkdtemp(), video_format="pt")
            >>> env = TransformedEnv(ParkourEnv(2, terrain=flat, num_threads=1, seed=0), Compose(
            ...     PixelRenderTransform(env_ids=[0, 1], width=32, height=24), VideoRecorder(logger, tag="chase")))
            >>> _ = env.rollout(3)
            >>> env.transform[-1].dump()
            >>> torch.load(glob.glob(f"{logger.log_dir}/demo/videos/chase_0.pt")[0]).shape  # reset + 3 steps
            torch.Size([1, 4, 3, 24, 64])
        """
        from parkour_torchrl.envs.render import ChaseCamera

        settings = (width, height, distance, azimuth, elevation)
        camera = self.__dict__.get("_chase_camera")
        if camera is None or self.__dict__.get("_chase_settings") != settings:
            if camera is not None:
                camera.close()
            camera = ChaseCamera(width, height, distance=distance, azimuth=azimuth, elevation=elevation)
            self.__dict__["_chase_camera"], self.__dict__["_chase_settings"] = camera, settings
        return camera.render(self, env_ids)

    def _write_tiles(self, env_ids: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> None:
        """Give simulations ``env_ids`` the pool geometry of tiles ``(rows, cols)``.

        :meth:`TerrainGrid.write_tile_fields` for the simulations whose tile changed.
        """
        # an env reset on the tile it already holds keeps its geometry: most resets leave
        # the level as it was, and the writes cost ~0.2 ms a partial reset at 256 envs
        tiles = torch.stack((rows, cols), dim=1)
        moved = (self._sim_tiles[env_ids] != tiles).any(dim=1)
        if not bool(moved.all()):
            env_ids, rows, cols, tiles = env_ids[moved], rows[moved], cols[moved], tiles[moved]
            if env_ids.numel() == 0:
                return
        self._sim_tiles[env_ids] = tiles
        self.terrain.write_tile_fields(self.sim, env_ids, rows, cols)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        # the views handed out before this reset: the rows it keeps are their values
        self._merge_source = self._handed_out
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            env_ids = torch.arange(self.num_envs)
        else:
            env_ids = reset.reshape(self.num_envs).to("cpu").nonzero().squeeze(-1)
        self._place(env_ids, update_levels=True)
        everyone = env_ids.numel() == self.num_envs
        env_ids = env_ids.to(self._sim_device)
        if self._randomize_episode_start:
            self._randomize_episode_start = False
            start = torch.randint(0, self.max_episode_steps, (env_ids.numel(),), generator=self._generator)
            self._episode_step[env_ids] = start.to(self._sim_device)
        if everyone:
            self._obs_buf = self._observe_placed(env_ids)
        else:
            out = self._obs_buf.clone()  # never write into tensors handed out by a previous step
            out[env_ids] = self._observe_placed(env_ids)
            self._obs_buf = out
        out = self._obs_tensordict(self._obs_buf)
        if self._diagnostics:
            out.set(DIAGNOSTICS_KEY, self._reset_diagnostics())
        return self._to_device(out)

    def _observe_placed(self, env_ids: torch.Tensor) -> torch.Tensor:
        """Observation rows of ``env_ids`` right after :meth:`_place`."""
        if self._tile_reset_cache is None or self._forward_on_reset:
            return self._observe_fresh(env_ids)
        rows = self._tile_reset_cache.lookup(self._tile_index[env_ids], env_ids, self._observe_fresh, self._scan_heights)
        command = obs_fns.command(self._command_vel[env_ids]).to(rows.dtype)
        for columns in self._packed.command_columns:
            rows[:, columns] = command
        if self._reset_joint_noise is not None:
            joint_pos = self.sim.qpos[env_ids][:, self.indices.joint_qpos] - self._default_q
            joint_pos = (joint_pos * layout.PROPRIO_SCALES["joint_pos"]).to(rows.dtype)
            for columns in self._packed.joint_pos_columns:
                rows[:, columns] = joint_pos
        rows[:, self._obs_slices[(layout.PRIV_PHYS_KEY,)]] = self._priv_phys[env_ids]
        return rows

    def _observe_fresh(self, env_ids: torch.Tensor) -> torch.Tensor:
        """:meth:`_observe_placed` computed from the simulation state."""
        everyone = env_ids.numel() == self.num_envs
        if self._forward_on_reset:
            return self._observe(None if everyone else env_ids)
        # a robot spawned in the air has no contact; without a forward the sensors still
        # hold the previous episode's values (see _spawn_touches_ground)
        state = self._reader.read(self.sim, None if everyone else env_ids, derived=False)
        contact = self._last_contact.new_zeros(env_ids.numel(), 4)
        return self._observe(None if everyone else env_ids, state=state, contact=contact)

    def _reset_proc_data(self, tensordict: TensorDictBase | None, tensordict_reset: TensorDictBase) -> TensorDictBase:
        """Merge a partial reset's output into ``tensordict`` without a masked copy of every leaf.

        :func:`~parkour_torchrl.envs.packed_obs.merge_partial_reset` when the input holds
        the views this env handed out; EnvBase's own merge otherwise.
        """
        merged = merge_partial_reset(tensordict, tensordict_reset, self._merge_source, self._merged_keys,
                                     self._done_keys, self.batch_size)
        return super()._reset_proc_data(tensordict, tensordict_reset) if merged is None else merged

    # ------------------------------------------------------------------ observations
    def _make_obs_layout(self) -> None:
        """Every observation entry is a column slice of one (num_envs, D) float32 buffer (:class:`PackedLayout`)."""
        self._packed = PackedLayout(tuple(self.reward_scales))
        self._obs_slices, self._obs_width = self._packed.slices, self._packed.width
        # the keys _reset_proc_data merges itself (built once, it runs every partial reset)
        self._merged_keys = set(self._obs_slices) | {(k,) for k in self._done_keys} | {("_reset",)}

    def _obs_tensordict(self, buffer: torch.Tensor, extra: Mapping[str, torch.Tensor] | None = None) -> TensorDict:
        """The nested observation TensorDict whose entries are views of ``buffer`` (:meth:`PackedLayout.tensordict`)."""
        depth = None if self._depth_shown is None else self._depth_shown.clone()  # held over steps: a copy each
        out, views = self._packed.tensordict(buffer, extra, depth)
        if buffer is self._obs_buf:
            # remembered so that the next partial reset can tell its input holds these views
            self._handed_out = dict(zip(self._obs_slices, views))
            if depth is not None:
                self._handed_out[(layout.DEPTH_KEY,)] = depth
        return out

    def _observe_all(self) -> torch.Tensor:
        return self._observe(None)

    def _observe(self, env_ids: torch.Tensor | None, *, state=None, contact=None) -> torch.Tensor:
        """Packed observation rows of ``env_ids`` (None: all) of robots just placed, from the current state.

        The reset path (its batch varies); a step's rows come from :class:`StepMath`.
        The heading and the scandot heights are refreshed, the reward terms are zero.
        ``state`` and ``contact`` are what the caller already read; None reads them.
        """
        if state is None:
            state = self._reader.read(self.sim, env_ids)
        sel = slice(None) if env_ids is None else env_ids
        if contact is None:
            contact = obs_fns.foot_contact(state.foot_force, self._last_contact[sel])[1]
        components = obs_fns.proprio_components(state, self._command_vel[sel], self._default_q, self._last_action[sel], contact)
        goal_yaws = obs_fns.goal_yaws(state.base_pos, self._goals.current()[sel], self._goals.next()[sel])
        heights = obs_fns.scan_heights(state.base_pos, state.yaw, self._scan_offsets, self.terrain.height_at)
        self._scan_heights[sel] = heights
        return self._pack_observation(
            proprio=obs_fns.concat_proprio(components), heading=obs_fns.heading(state.yaw, *goal_yaws),
            scandots=obs_fns.scandots_from_heights(state.base_pos, heights), priv_phys=self._priv_phys[sel],
            priv_robot=obs_fns.priv_robot(state), reward_terms=0.0,
            episode_distance=(state.base_pos[:, :2] - self._spawn[sel, :2]).norm(dim=-1, keepdim=True))

    def _pack_observation(self, **parts: torch.Tensor | float) -> torch.Tensor:
        """One (n, D) float32 buffer of observation rows (:meth:`PackedLayout.pack`)."""
        return self._packed.pack(**parts, device=self._sim_device)

    def _to_device(self, td: TensorDict) -> TensorDict:
        return td if self.device == self._sim_device else td.to(self.device, non_blocking=True)

    # ------------------------------------------------------------------ step
    def _check_action(self, action: torch.Tensor | None) -> torch.Tensor:
        spec = self.action_spec
        if action is None:
            raise ConfigError(
                f"ParkourEnv.step needs an 'action' entry (shape {tuple(spec.shape)}, dtype {spec.dtype}); "
                "the tensordict has none"
            )
        if action.shape != spec.shape or action.dtype != spec.dtype:
            raise ConfigError(
                f"action must match the action spec: shape {tuple(spec.shape)}, dtype {spec.dtype}; "
                f"got shape {tuple(action.shape)}, dtype {action.dtype}"
            )
        return action.to(self._sim_device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._check_action(tensordict.get("action"))
        bad_action = ~torch.isfinite(action).all(dim=-1)
        if self._sim_device.type != "cpu" or bad_action.any():  # no host sync per step on a GPU
            # A non-finite action never reaches MuJoCo (it would zero the controls of
            # that simulation mid-step): the env terminates as if it diverged.
            action = torch.where(bad_action[:, None], torch.zeros_like(action), action)
        action = action.clamp(-go2.ACTION_CLIP, go2.ACTION_CLIP)
        applied = self._action if self.action_delay else action
        target = self._default_q + go2.ACTION_SCALE * applied.to(self._dtype)
        if self._act_slice is not None:
            self.sim.ctrl[:, self._act_slice] = target
        else:
            self.sim.ctrl.index_copy_(1, self._act_idx, target)

        diverged = self.sim.step(go2.DECIMATION) | bad_action
        self._global_step += 1
        self._episode_step += 1
        self._stepped.fill_(True)
        if self._command_resample_steps is not None:
            # every env draws every step, so that which envs are due needs no host sync
            low, high = self.randomization.command_vel
            draw = torch.rand(self.num_envs, generator=self._step_generator, device=self._sim_device,
                              dtype=self._command_vel.dtype)
            due = self._episode_step % self._command_resample_steps == 0
            self._command_vel = torch.where(due, draw * (high - low) + low, self._command_vel)

        state = self._reader.read(self.sim)
        refresh = self._global_step % self.obs_refresh_steps == 0
        feet_on_edge = self.terrain.edge_at(state.foot_pos[..., :2].float())
        if refresh:
            self._scan_heights.copy_(obs_fns.scan_heights(state.base_pos, state.yaw, self._scan_offsets,
                                                          self.terrain.height_at))
        m = self._step_math(state, self._goals, action=action, last_action=self._last_action,
                            last_joint_vel=self._last_joint_vel, last_joint_torque=self._last_torque,
                            last_contact=self._last_contact, default_joint_pos=self._default_q, is_flat=self._is_flat,
                            command_vel=self._command_vel, terrain_level=self._level, feet_on_edge=feet_on_edge,
                            spawn=self._spawn, episode_step=self._episode_step, scan_heights=self._scan_heights,
                            extras={name: fn(self, state) for name, fn in self._context_inputs.items()})
        reward, terminated = m.reward, m.failed | diverged
        truncated = m.timed_out & ~terminated  # the time-out terms: EP's time-out and last goal passed

        self._last_action = action
        self._action = action
        # EP refreshes the heading and the ground heights under the scandots every
        # obs_refresh_steps steps, but reads the base height at every step
        # (legged_robot.py: measured_heights in _post_physics_step_callback, the scan
        # in compute_observations).
        heading = m.heading if refresh else self._obs_buf[:, self._obs_slices[(layout.HEADING_KEY,)]]
        buf = self._pack_observation(proprio=m.proprio, heading=heading, scandots=m.scandots,
                                     priv_phys=self._priv_phys, priv_robot=m.priv_robot,
                                     reward_terms=m.reward_terms, episode_distance=m.episode_distance)
        if self._sim_device.type != "cpu" or diverged.any():  # no host sync per step on a GPU
            self._diverged_count += diverged.sum()
            reward = torch.where(diverged, torch.zeros_like(reward), reward)
            buf.nan_to_num_(nan=0.0, posinf=0.0, neginf=0.0)
        self._obs_buf = buf
        self._last_joint_vel = state.joint_vel
        self._last_torque = state.joint_torque  # the reader's own copy
        self._last_contact = m.contact

        if self._push_steps is not None and self._global_step % self._push_steps == 0:
            v = self.randomization.push_vel_xy
            push = 2 * torch.rand(self.num_envs, 2, generator=self._step_generator, device=self._sim_device,
                                  dtype=self.sim.qvel.dtype) - 1
            self.sim.qvel[:, self.indices.base_qvel : self.indices.base_qvel + 2] = push * v

        if self.depth_camera is not None and self._global_step % self.depth_camera.config.update_interval == 0:
            # EP's depth buffer: the policy is handed the previous capture (one capture of lag)
            self._depth_shown, self._depth_last = self._depth_last, self.depth_camera.render()

        done = terminated | truncated
        out = self._obs_tensordict(buf, {"reward": reward.float()[:, None], "done": done[:, None],
                                         "terminated": terminated[:, None], "truncated": truncated[:, None]})
        if self._diagnostics:
            out.set(DIAGNOSTICS_KEY, diagnostics_tensordict(self.sim.qpos, state.base_pos, state.foot_pos, m.contact,
                                                            m.contact_filtered, feet_on_edge, self._goals.goal_index))
        return self._to_device(out)

    # ------------------------------------------------------------------ diagnostics (opt-in)
    @property
    def diagnostics(self) -> bool:
        """Whether outputs hold the ``"diagnostics"`` entries (:mod:`.diagnostics`); settable between steps.

        Setting it adds the entries to the observation spec or removes them. A
        ``TransformedEnv`` around the env caches its specs: call its ``empty_cache()``
        after switching (:func:`parkour_torchrl.eval.rollout.diagnostics_on` does both).

        Examples:
            >>> env = ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0, diagnostics=True)
            >>> env.reset()["diagnostics", "base_pos"].shape, "diagnostics" in env.observation_spec.keys()
            (torch.Size([2, 3]), True)
            >>> env.diagnostics = False
            >>> "diagnostics" in env.reset().keys(), "diagnostics" in env.observation_spec.keys()
            (False, False)
        """
        return self._diagnostics

    @diagnostics.setter
    def diagnostics(self, enabled: bool) -> None:
        if not isinstance(enabled, bool):
            raise ConfigError(f"diagnostics must be true or false, got {enabled!r}")
        if enabled == self._diagnostics:
            return
        locked = self.is_spec_locked
        if locked:
            self.set_spec_lock_(False)
        try:
            if enabled:
                self.observation_spec[DIAGNOSTICS_KEY] = diagnostics_spec(self.batch_size, self.mj_model.nq,
                                                                          self._dtype, self.device)
            else:
                del self.observation_spec[DIAGNOSTICS_KEY]
        finally:
            if locked:
                self.set_spec_lock_(True)
        self.empty_cache()
        self._diagnostics = enabled

    def _reset_diagnostics(self) -> TensorDict:
        # without a forward at reset the simulator has no foot positions or forces yet (zeros then)
        state = self._reader.read(self.sim, derived=self._forward_on_reset)
        contact = obs_fns.foot_contact(state.foot_force, self._last_contact.new_zeros(self.num_envs, 4))[0]
        on_edge = self.terrain.edge_at(state.foot_pos[..., :2].float()) & self._forward_on_reset
        return diagnostics_tensordict(self.sim.qpos, state.base_pos, state.foot_pos, contact, contact, on_edge,
                                      self._goals.goal_index)

    def _make_step_math(self, compiled: bool) -> StepMath:
        return StepMath(self.reward_terms, self.clip_reward_at_zero, self.dt, compile=compiled,
                        **self._step_math_kwargs)

    def compile(self, **kwargs: Any) -> "ParkourEnv":
        """Compile what of a step torch can trace: the step math (``compile_step_math=True``); returns ``self``.

        TorchRL's ``EnvBase.compile`` (also reached by ``ParkourEnv(..., compile=True)``)
        would trace the whole ``step_and_maybe_reset``, which breaks its graph at every
        MuJoCo call; here the math after the physics is compiled into one graph
        (:class:`~parkour_torchrl.envs.step_math.StepMath`, static shapes, fullgraph)
        instead. :meth:`eager` undoes it.

        Raises:
            ConfigError: for any ``torch.compile`` keyword: the step math's settings are fixed.
        """
        if kwargs:
            raise ConfigError(f"ParkourEnv.compile compiles its step math with fixed settings (fullgraph, static "
                              f"shapes) and takes no torch.compile arguments; got {sorted(kwargs)}")
        self._step_math = self._make_step_math(True)
        return self

    def eager(self) -> "ParkourEnv":
        """Run the step math eagerly again (undoes :meth:`compile`); returns ``self``."""
        self._step_math = self._make_step_math(False)
        return self

    @property
    def step_math_compiled(self) -> bool:
        """Whether the step math runs through ``torch.compile``."""
        return self._step_math.compiled

    def _set_seed(self, seed: int | None) -> None:
        seed = _fresh_seed() if seed is None else int(seed)
        self._generator.manual_seed(seed)
        self._step_generator.manual_seed(seed + 1)
        if self.depth_camera is not None:
            self.depth_camera.generator.manual_seed(seed + 2)
        if self._global_step == 0 and self._levels_from_constructor:
            # Not stepped yet, levels not loaded: the initial levels, drawn at construction from the constructor's
            # seed (the OS's for seed=None), are drawn again from this one, as the constructor
            # draws them (its first draw of a generator so seeded): the same levels as
            # ParkourEnv(seed=seed), and the env's generator left as set_seed always left it.
            rows, cols = self.curriculum.initial_levels(self.num_envs, torch.Generator().manual_seed(seed))
            self._rows, self._cols = rows.long(), cols.long()
