"""ParkourEnv: a batched TorchRL environment of Go2 parkour on MuJoCo.

One Go2 per environment, each on its own terrain tile (a simulation carries only its
tile's pool of boxes, rewritten when the curriculum moves it), all stepped together by
a :class:`~parkour_torchrl.sim.backends.base.SimBackend` (``mujoco.batch``: C threads,
GIL released). The env composes separate parts, each in its own module:

* robot: :mod:`parkour_torchrl.robots.go2_model`; terrain, curriculum: :mod:`parkour_torchrl.terrain`;
* model and simulator: :mod:`.build`; specs: :mod:`.specs`; resets: :mod:`.spawn`; each env's
  tile and its curriculum moves: :mod:`.levels`; a reset's observation rows: :mod:`.reset_obs`;
* per-env episode state: :mod:`.episode`; the step's math: :mod:`.step_math`;
* robot state: :mod:`.state`; observations: :mod:`.observations`, packed: :mod:`.packed_obs`;
  rewards: :mod:`.rewards`; terminations: :mod:`.terminations`; goals: :mod:`.goals`; events
  (command resampling, pushes): :mod:`.events`; randomisation: :mod:`.randomization`;
  diagnostics: :mod:`.diagnostics`; the chase camera of ``render``: :mod:`.render`.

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

from typing import Any, Mapping, Sequence

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from parkour_torchrl import layout
from parkour_torchrl.envs import observations as obs_fns
from parkour_torchrl.envs.build import PER_ENV_FIELDS, compose_model, fresh_seed, make_sim, make_terrain, torch_threads
from parkour_torchrl.envs.config import ParkourEnvConfig
from parkour_torchrl.envs.diagnostics import (
    DIAGNOSTICS_KEY,
    diagnostics_tensordict,
    reset_diagnostics,
    switch_diagnostics,
)
from parkour_torchrl.envs.episode import EpisodeState
from parkour_torchrl.envs.events import EventContext, EventSchedule, default_event_terms
from parkour_torchrl.envs.goals import GoalRule
from parkour_torchrl.envs.levels import TerrainLevels
from parkour_torchrl.envs.packed_obs import PackedLayout, TileResetCache, merge_partial_reset
from parkour_torchrl.envs.randomization import RandomizationWriter, sample_randomization
from parkour_torchrl.envs.reset_obs import ResetObserver
from parkour_torchrl.envs.rewards import RewardTerm, feet_edge_min_level
from parkour_torchrl.envs.spawn import Spawner, TileSlots
from parkour_torchrl.envs.specs import DONE_KEYS, checked_action, env_specs
from parkour_torchrl.envs.state import StateReader
from parkour_torchrl.envs.step_math import StepMath
from parkour_torchrl.envs.terminations import TerminationTerm
from parkour_torchrl.envs.terms import context_inputs
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots import go2
from parkour_torchrl.robots.go2_model import Go2Indices
from parkour_torchrl.sensors.depth_camera import DepthCamera
from parkour_torchrl.sim.backends import SimBackend
from parkour_torchrl.sim.ops import index_as_slice
from parkour_torchrl.terrain import NUM_GOALS, Curriculum

__all__ = ["PER_ENV_FIELDS", "ParkourEnv", "compose_model"]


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
        events: the :class:`~parkour_torchrl.envs.events.EventSchedule` of its event terms
            (``"command"``, ``"push"`` from the config; assign another to add your own).
        episode: the per-env :class:`~parkour_torchrl.envs.episode.EpisodeState`.
        goal_rule: the :class:`~parkour_torchrl.envs.goals.GoalRule` (reach radius and delay).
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
        super().__init__(device=cfg.device, batch_size=torch.Size([num_envs]))
        self.num_envs, self.dt, self.torch_threads = num_envs, go2.POLICY_DT, cfg.torch_threads
        self.max_episode_steps = int(round(cfg.episode_length_s / self.dt))
        self.action_delay, self.obs_refresh_steps = cfg.action_delay, cfg.obs_refresh_steps
        self.randomization, self.clip_reward_at_zero = cfg.randomization, cfg.clip_reward_at_zero
        self._randomize_episode_start = cfg.random_initial_episode_length
        self.initial_seed = fresh_seed() if seed is None else seed
        self._generator = torch.Generator().manual_seed(self.initial_seed)

        # --- terms: rewards, terminations and events --------------------------------
        self.reward_terms: dict[str, RewardTerm] = dict(cfg.reward_terms)
        self.reward_scales: dict[str, float] = {name: term.weight for name, term in self.reward_terms.items()}
        self.termination_terms: dict[str, TerminationTerm] = dict(cfg.termination_terms)
        # the values the terms declared they read, computed after the physics of every step
        self._context_inputs = context_inputs(self.reward_terms, self.termination_terms)
        self.events = EventSchedule(default_event_terms(cfg.command_resample_s, cfg.randomization), self.dt)

        # --- terrain, model and simulator: robot + one tile's pool of terrain boxes --
        # The terrain is built once, here: an unseeded env's is seed 0's, not its drawn seed's,
        # so that set_seed (which cannot rebuild the model) makes unseeded envs repeat.
        self.terrain = make_terrain(cfg.terrain, 0 if seed is None else seed)
        self.sim: SimBackend = make_sim(self.terrain, cfg.backend, num_envs, robot_mjcf=cfg.robot_mjcf,
                                        num_threads=cfg.num_threads, device=cfg.device, nconmax=cfg.nconmax,
                                        njmax=cfg.njmax)
        self.mj_model: mujoco.MjModel = self.sim.model
        self.indices = Go2Indices.from_model(self.mj_model)
        # every per-env tensor lives with the simulation state, in its precision
        self._sim_device, self._dtype = dev, f64 = self.sim.device, self.sim.dtype
        if self.terrain.device != dev:
            self.terrain = self.terrain.to(dev)
        self._reader = StateReader(self.indices, dev)
        self._tiles = TileSlots(self.terrain, self.sim)
        self._randomizer = RandomizationWriter(self.sim, self.indices)
        self._spawner = Spawner(self.mj_model, self.indices, self.terrain, reset_joint_noise=cfg.reset_joint_noise,
                                spawn_xy_range=cfg.spawn_xy_range, spawn_yaw_range=cfg.spawn_yaw_range, dtype=f64,
                                device=dev)
        self._default_q = self._spawner.default_q
        # its own generator: drawing camera poses leaves every other draw as without it
        self.depth_camera: DepthCamera | None = None if cfg.depth_camera is None else DepthCamera(
            self.sim, cfg.depth_camera, generator=torch.Generator().manual_seed(self.initial_seed + 2))
        # the frame the policy is shown and the latest capture (shown from the next one on);
        # never handed out themselves, so that a transform writing into an output in place
        # cannot change a later step's frame
        self._depth_shown: torch.Tensor | None = None
        self._depth_last: torch.Tensor | None = None

        # --- curriculum ---------------------------------------------------------------
        self.curriculum_enabled = cfg.curriculum is not False
        self.curriculum = Curriculum(self.terrain.num_rows, self.terrain.num_cols,
                                     episode_length_s=float(cfg.episode_length_s), **(cfg.curriculum or {}))
        self._levels = TerrainLevels(self.curriculum, num_envs, self._generator)

        # --- the episode state and the step's math --------------------------------------
        self.episode = EpisodeState.zeros(num_envs, NUM_GOALS, f64, dev)
        self._priv_phys_center = obs_fns.priv_phys_center()
        self._scan_offsets = obs_fns.scandot_offsets(f64).to(dev)
        self._act_idx = torch.as_tensor(self.indices.actuators, dtype=torch.long, device=dev)
        self._act_slice = index_as_slice(self.indices.actuators)
        self.goal_rule = GoalRule(cfg.goal_reach_radius, int(round(cfg.goal_reach_delay_s / self.dt)))
        self._step_math_kwargs = dict(
            termination_terms=self.termination_terms, dtype=f64, device=dev, max_episode_steps=self.max_episode_steps,
            goal_rule=self.goal_rule, termination_penalty=float(cfg.termination_penalty),
            feet_edge_min_level=feet_edge_min_level(cfg.feet_edge_min_difficulty, self.terrain.num_rows))
        self._step_math = self._make_step_math(cfg.compile_step_math)
        self._global_step = 0
        # draws made every step (the events) come from a generator where the simulation
        # lives: a host draw copied per step would wait for the GPU
        self._step_generator = torch.Generator(device=dev)
        self._step_generator.manual_seed(self.initial_seed + 1)
        self._event_context = EventContext(self.sim, self.indices, self.episode, self._step_generator)
        self._diverged_count = torch.zeros((), dtype=torch.long, device=dev)  # read only by num_diverged
        self._obs_buf: torch.Tensor | None = None
        self._handed_out: dict | None = None
        self._merge_source: dict | None = None
        self._done_keys = DONE_KEYS

        depth = self.depth_camera
        for name, spec in env_specs(self.batch_size, self.device, tuple(self.reward_scales),
                                    None if depth is None else depth.image_shape,
                                    0.0 if depth is None else depth.config.far).items():
            setattr(self, name, spec)
        self._diagnostics = False
        self.diagnostics = diagnostics
        # every observation entry is a column slice of one (num_envs, D) float32 buffer
        self._packed = PackedLayout(tuple(self.reward_scales))
        self._obs_slices, self._obs_width = self._packed.slices, self._packed.width
        # the keys _reset_proc_data merges itself (built once, it runs every partial reset)
        self._merged_keys = set(self._obs_slices) | {(k,) for k in self._done_keys} | {("_reset",)}
        self._observer = ResetObserver(self._packed, self._reader, self.sim, self.indices, self.episode,
                                       self._spawner, self.terrain, self._scan_offsets)
        # --- the first episodes -----------------------------------------------------------
        self._forward_on_reset = True
        self._place(torch.arange(num_envs), update_levels=False)
        self._forward_on_reset = self._spawner.touches_ground()
        self._obs_buf = self._observer.observe(None)
        # a reset's row computed once per tile and patched (measured at 256 envs, ~6 resets
        # a step: 1.06 -> 0.20 ms a step); the joint_pos columns are patched like the command
        self._tile_reset_cache: TileResetCache | None = None
        if self._spawner.deterministic and not self._forward_on_reset:
            self._tile_reset_cache = TileResetCache(self.terrain.num_rows * self.terrain.num_cols, self._obs_width,
                                                    f64, dev)

    @property
    def backend(self) -> str:
        """The name of the simulator backend (``sim.name``)."""
        return self.sim.name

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
        return self._levels.rows.clone()

    @property
    def terrain_cols(self) -> torch.Tensor:
        """(num_envs,) long, the terrain column (type) of each env."""
        return self._levels.cols.clone()

    @property
    def goal_index(self) -> torch.Tensor:
        """(num_envs,) long, the active goal of each env (8 once all are passed)."""
        return self.episode.goal_index.clone()

    @property
    def command_vel(self) -> torch.Tensor:
        """(num_envs,) the forward-velocity command of each env."""
        return self.episode.command_vel.clone()

    def curriculum_state_dict(self) -> dict:
        """Levels and curriculum counters, to resume training where it stopped."""
        return {**self._levels.state_dict(), "num_diverged": self.num_diverged}

    def load_curriculum_state_dict(self, state: Mapping) -> None:
        """Restore :meth:`curriculum_state_dict`; every env is re-placed on its restored tile.

        Raises:
            ValueError: if the number of envs or the grid size differ.
        """
        self._levels.load_state_dict(state)
        self.num_diverged = int(state.get("num_diverged", self.num_diverged))
        self._place(torch.arange(self.num_envs), update_levels=False)
        self._obs_buf = self._observe_placed(torch.arange(self.num_envs, device=self._sim_device))

    # ------------------------------------------------------------------ reset
    def _place(self, env_ids: torch.Tensor, update_levels: bool) -> None:
        """Move ``env_ids`` to their (possibly promoted) tiles and start their episodes."""
        if env_ids.numel() == 0:
            return
        gen, episode = self._generator, self.episode
        k = env_ids.numel()
        # env_ids, rows and cols stay on the CPU (the curriculum's and the tiles'
        # bookkeeping); ids index the per-env tensors where the simulation lives.
        ids = env_ids.to(self._sim_device)
        if update_levels and self.curriculum_enabled:
            self._levels.update(env_ids, ids, episode, self.sim.qpos, gen)
        rows, cols = self._levels.rows[env_ids], self._levels.cols[env_ids]
        self._tiles.write(env_ids, rows, cols)
        episode.tile_index[ids] = (rows * self.terrain.num_cols + cols).to(self._sim_device)
        params = sample_randomization(k, self.randomization, gen)
        stale_constants = self._randomizer.write(ids, params, refresh=False)
        episode.command_vel[ids] = params["command_vel"].to(episode.command_vel)
        episode.priv_phys[ids] = (params["priv_phys"] - self._priv_phys_center).float().to(self._sim_device)
        episode.is_flat[ids] = self.terrain.is_flat[rows, cols].to(self._sim_device)
        episode.terrain_level[ids] = rows.to(self._sim_device)

        self.sim.reset(ids)
        spawn = self._spawner.place(self.sim, ids, rows, cols, gen)
        # set_const here, right before the forward when there is one: the simulation
        # threads sleep between calls and each wake-up costs ~0.3 ms (measured: forward
        # of 6 sims 0.08 ms right after another call, 0.4 ms after 1 ms of Python).
        # Deferring it to the start of the next step measured slower (a median ~3% a step).
        if stale_constants.numel():
            self.sim.refresh_constants(stale_constants)
        if self._forward_on_reset:
            self.sim.forward(ids)
        episode.spawn[ids] = spawn
        episode.goals[ids] = self.terrain.goals[rows, cols].to(episode.goals)
        episode.start(ids)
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

    # The public entry points only wrap TorchRL's own in the torch thread setting, so
    # that TorchRL's per-step bookkeeping (done checks, the partial-reset merge) runs
    # single-threaded too; their behaviour is EnvBase's.
    def step(self, tensordict: TensorDictBase) -> TensorDictBase:
        with torch_threads(self.torch_threads):
            return super().step(tensordict)

    def reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        with torch_threads(self.torch_threads):
            return super().reset(tensordict, **kwargs)

    def step_and_maybe_reset(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        with torch_threads(self.torch_threads):
            return super().step_and_maybe_reset(tensordict)

    def render(self, env_ids: int | Sequence[int] = 0, *, width: int = 480, height: int = 360,
               distance: float = 2.0, azimuth: float = 20.0, elevation: float = -20.0) -> np.ndarray:
        """An RGB frame of the chosen envs from a chase camera, side by side (:func:`~parkour_torchrl.envs.render.render_chase`).

        What TorchRL's ``PixelRenderTransform`` calls (its keyword arguments reach this
        method), so that ``VideoRecorder`` and the loggers can record the env.
        """
        from parkour_torchrl.envs.render import render_chase

        return render_chase(self, env_ids, width=width, height=height, distance=distance, azimuth=azimuth,
                            elevation=elevation)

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
            self.episode.episode_step[env_ids] = start.to(self._sim_device)
        if everyone:
            self._obs_buf = self._observe_placed(env_ids)
        else:
            out = self._obs_buf.clone()  # never write into tensors handed out by a previous step
            out[env_ids] = self._observe_placed(env_ids)
            self._obs_buf = out
        out = self._obs_tensordict(self._obs_buf)
        if self._diagnostics:
            out.set(DIAGNOSTICS_KEY, reset_diagnostics(self._reader, self.sim, self.terrain, self.episode,
                                                       self._forward_on_reset))
        return self._to_device(out)

    def _observe_placed(self, env_ids: torch.Tensor) -> torch.Tensor:
        """Observation rows of ``env_ids`` right after :meth:`_place` (:meth:`.reset_obs.ResetObserver.placed`)."""
        return self._observer.placed(env_ids, self._tile_reset_cache, self._forward_on_reset)

    def _reset_proc_data(self, tensordict: TensorDictBase | None, tensordict_reset: TensorDictBase) -> TensorDictBase:
        """Merge a partial reset's output into ``tensordict`` without a masked copy of every leaf.

        :func:`~parkour_torchrl.envs.packed_obs.merge_partial_reset` when the input holds
        the views this env handed out; EnvBase's own merge otherwise.
        """
        merged = merge_partial_reset(tensordict, tensordict_reset, self._merge_source, self._merged_keys,
                                     self._done_keys, self.batch_size)
        return super()._reset_proc_data(tensordict, tensordict_reset) if merged is None else merged

    # ------------------------------------------------------------------ observations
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

    def _to_device(self, td: TensorDict) -> TensorDict:
        return td if self.device == self._sim_device else td.to(self.device, non_blocking=True)

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action, bad_action = checked_action(self.action_spec, tensordict.get("action"), self._sim_device)
        episode = self.episode
        applied = episode.last_action if self.action_delay else action
        target = self._default_q + go2.ACTION_SCALE * applied.to(self._dtype)
        if self._act_slice is not None:
            self.sim.ctrl[:, self._act_slice] = target
        else:
            self.sim.ctrl.index_copy_(1, self._act_idx, target)

        diverged = self.sim.step(go2.DECIMATION) | bad_action
        self._global_step += 1
        episode.episode_step += 1
        episode.stepped.fill_(True)
        self.events.run("post_physics", self._event_context, self._global_step)

        state = self._reader.read(self.sim)
        refresh = self._global_step % self.obs_refresh_steps == 0
        feet_on_edge = self.terrain.edge_at(state.foot_pos[..., :2].float())
        if refresh:
            episode.scan_heights.copy_(obs_fns.scan_heights(state.base_pos, state.yaw, self._scan_offsets,
                                                            self.terrain.height_at))
        # reads the episode state and carries it forward (goals, last action, joints, contact)
        m = self._step_math(state, episode, action=action, default_joint_pos=self._default_q, feet_on_edge=feet_on_edge,
                            extras={name: fn(self, state) for name, fn in self._context_inputs.items()})
        reward, terminated = m.reward, m.failed | diverged
        truncated = m.timed_out & ~terminated  # the time-out terms: EP's time-out and last goal passed

        # EP refreshes the heading and the ground heights under the scandots every
        # obs_refresh_steps steps, but reads the base height at every step
        # (legged_robot.py: measured_heights in _post_physics_step_callback, the scan
        # in compute_observations).
        heading = m.heading if refresh else self._obs_buf[:, self._obs_slices[(layout.HEADING_KEY,)]]
        buf = self._packed.pack(proprio=m.proprio, heading=heading, scandots=m.scandots, priv_phys=episode.priv_phys,
                                priv_robot=m.priv_robot, reward_terms=m.reward_terms,
                                episode_distance=m.episode_distance, device=self._sim_device)
        if self._sim_device.type != "cpu" or diverged.any():  # no host sync per step on a GPU
            self._diverged_count += diverged.sum()
            reward = torch.where(diverged, torch.zeros_like(reward), reward)
            buf.nan_to_num_(nan=0.0, posinf=0.0, neginf=0.0)
        self._obs_buf = buf
        self.events.run("post_step", self._event_context, self._global_step)

        if self.depth_camera is not None and self._global_step % self.depth_camera.config.update_interval == 0:
            # EP's depth buffer: the policy is handed the previous capture (one capture of lag)
            self._depth_shown, self._depth_last = self._depth_last, self.depth_camera.render()

        done = terminated | truncated
        out = self._obs_tensordict(buf, {"reward": reward.float()[:, None], "done": done[:, None],
                                         "terminated": terminated[:, None], "truncated": truncated[:, None]})
        if self._diagnostics:
            out.set(DIAGNOSTICS_KEY, diagnostics_tensordict(self.sim.qpos, state.base_pos, state.foot_pos, m.contact,
                                                            m.contact_filtered, feet_on_edge, episode.goal_index))
        return self._to_device(out)

    @property
    def diagnostics(self) -> bool:
        """Whether outputs hold the ``"diagnostics"`` entries (:mod:`.diagnostics`); settable between steps,
        which adds the entries to the observation spec or removes them (:func:`.diagnostics.switch_diagnostics`)."""
        return self._diagnostics

    @diagnostics.setter
    def diagnostics(self, enabled: bool) -> None:
        if enabled is not self._diagnostics:  # a value that is not a bool reaches the check there
            switch_diagnostics(self, enabled, self.mj_model.nq, self._dtype)
            self._diagnostics = enabled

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
        seed = fresh_seed() if seed is None else int(seed)
        self._generator.manual_seed(seed)
        self._step_generator.manual_seed(seed + 1)
        if self.depth_camera is not None:
            self.depth_camera.generator.manual_seed(seed + 2)
        if self._global_step == 0 and self._levels.drawn:
            # Not stepped yet, levels not loaded: the initial levels, drawn at construction from the constructor's
            # seed (the OS's for seed=None), are drawn again from this one, as the constructor
            # draws them (its first draw of a generator so seeded): the same levels as
            # ParkourEnv(seed=seed), and the env's generator left as set_seed always left it.
            self._levels.redraw(seed)
