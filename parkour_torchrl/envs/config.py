""":class:`ParkourEnvConfig`: every setting of a :class:`~parkour_torchrl.envs.ParkourEnv`, its default and its check.

``ParkourEnv(**fields)`` and ``ParkourEnv(config=ParkourEnvConfig(...))`` are the same
env; keyword arguments given beside a ``config`` replace its fields. The config is
frozen and checked when it is made, so a bad value fails with a
:class:`~parkour_torchrl.errors.ConfigError` naming it before any simulation is built.
:meth:`ParkourEnvConfig.paper` is the paper's setting (EP ``legged_robot_config.py``:
6144 envs on the 10 x 40 grid of its five terrain types, roughened, 20 s episodes).
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass, field
from typing import Any, Mapping

import torch

from parkour_torchrl.envs import terminations as term_fns
from parkour_torchrl.envs.randomization import Randomization
from parkour_torchrl.envs.rewards import RewardTerm, resolve_reward_terms
from parkour_torchrl.envs.terms import context_inputs
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.robots import go2
from parkour_torchrl.sensors.depth_camera import DepthCameraConfig
from parkour_torchrl.sim.backends import BACKENDS, SimBackend
from parkour_torchrl.terrain import TerrainConfig, TerrainGrid
from parkour_torchrl.terrain.curriculum import Curriculum
from parkour_torchrl.utils.config import (
    boolean,
    check_fields,
    field_defaults,
    finite_number,
    non_negative_int,
    non_negative_number,
    optional,
    positive_int,
    positive_number,
    resolve_device,
    rule,
)

CURRICULUM_KEYS: tuple[str, ...] = ("max_init_level", "promote_distance_ratio", "demote_distance_ratio")


def _joint_noise(noise: Any) -> tuple[float, float] | None:
    if noise is None:
        return None
    try:
        low, high = (float(v) for v in noise)
    except (TypeError, ValueError):
        raise ConfigError(f"reset_joint_noise must be (low, high) in rad or None, got {noise!r}") from None
    if not (finite_number(low) is None and finite_number(high) is None and low <= high):
        raise ConfigError(f"reset_joint_noise must be finite with low <= high, got {noise!r}")
    return (low, high) if (low, high) != (0.0, 0.0) else None


def _terrain(terrain: Any) -> TerrainGrid | dict:
    if isinstance(terrain, TerrainGrid):
        return terrain
    if terrain is None:
        terrain = {}
    if not isinstance(terrain, Mapping):
        raise ConfigError(f"terrain must be a TerrainGrid, a dict of TerrainConfig fields or None, got {type(terrain).__name__}")
    # TerrainConfig's defaults filled in and lists (YAML's) as tuples, so that equal settings
    # compare equal however they were written (a config group lists every field, a call a few)
    terrain = {**field_defaults(TerrainConfig), **terrain}
    return {key: tuple(value) if _is_sequence(value) else value for key, value in terrain.items()}


def _is_sequence(value: Any) -> bool:
    """A list, a tuple or OmegaConf's ListConfig: anything indexable with a length but a string or a dict."""
    return hasattr(value, "__len__") and hasattr(value, "__getitem__") and not isinstance(value, (str, Mapping))


def _curriculum(curriculum: Any) -> dict | bool:
    if curriculum is None or curriculum is True:
        curriculum = {}
    if curriculum is False:
        return False
    if not isinstance(curriculum, Mapping):
        raise ConfigError(f"curriculum must be a dict of {CURRICULUM_KEYS}, a bool or None, got {curriculum!r}")
    unknown = set(curriculum) - set(CURRICULUM_KEYS)
    if unknown:
        raise ConfigError(f"curriculum: unknown keys {sorted(unknown)}; expected some of {CURRICULUM_KEYS}")
    # Curriculum's defaults filled in, as for the terrain
    defaults = inspect.signature(Curriculum).parameters
    return {**{key: defaults[key].default for key in CURRICULUM_KEYS}, **curriculum}


@dataclass(frozen=True)
class ParkourEnvConfig:
    """The settings of a :class:`~parkour_torchrl.envs.ParkourEnv`, checked when made.

    Args:
        num_envs: number of environments.
        terrain: a :class:`TerrainGrid`, or a dict of :class:`TerrainConfig` fields (plus
            an optional ``seed``), or ``None`` for the default grid.
        robot_mjcf: an MJCF file of a Go2 instead of the built-in model (see
            :func:`parkour_torchrl.robots.go2_model.go2_spec`).
        rewards: changes to the reward terms of paper Table III
            (:data:`~parkour_torchrl.envs.rewards.PAPER_REWARD_TERMS`), per name: a number
            sets that term's weight, ``None`` drops it, ``{"weight": w, "params": {...}}``
            sets either, a :class:`~parkour_torchrl.envs.rewards.RewardTerm` replaces it or
            adds a term (logged as ``("reward_terms", name)`` like the others); a weight
            turns on an optional built-in
            (:data:`~parkour_torchrl.envs.rewards.OPTIONAL_REWARD_TERMS`: ``alive``, ``feet_air_time``).
        terminations: changes to EP's termination terms
            (:func:`~parkour_torchrl.envs.terminations.ep_termination_terms` with this
            config's ``max_roll``, ``max_pitch``, ``min_base_height``), per name: ``None``
            drops one, a :class:`~parkour_torchrl.envs.terminations.TerminationTerm`
            replaces or adds one.
        clip_reward_at_zero: clip the total reward at 0 from below (EP).
        termination_penalty: added to the reward of the step on which a failure term
            ends the episode, after the clip at 0 (as legged_gym adds its ``termination``
            term after ``only_positive_rewards``); a negative number makes a fall cost
            something even where the clipped reward is 0. EP and the paper: 0.
        randomization: a :class:`Randomization` or a dict of its fields (paper Table II).
        curriculum: dict with any of ``max_init_level``, ``promote_distance_ratio``,
            ``demote_distance_ratio``, or ``False`` to keep every env on its initial tile.
        episode_length_s: time-out (s), a truncation.
        action_delay: apply the previous step's action (one policy step of delay). An
            attribute of the env too: EP switches it on part-way through training
            (``delay_update_global_steps``), which a recipe does by setting it.
        reset_joint_noise: ``(low, high)`` rad: at every reset each joint starts at its
            default plus u[low, high] (EP ``_reset_dofs``: u[0, 0.9]), clipped to the
            joint's range; ``None`` (or ``(0, 0)``) starts every episode in the default pose.
        random_initial_episode_length: the first reset of every env after construction
            starts it at a uniformly random step of its episode, so that time-outs do not
            come in lockstep (rsl_rl ``OnPolicyRunner.learn(init_at_random_ep_len=True)``).
        command_resample_s: the forward-velocity command is resampled from
            ``randomization.command_vel`` every this many seconds of an episode (EP
            ``commands.resampling_time = 6``); ``None`` keeps it for the whole episode.
        obs_refresh_steps: heading and scandots are refreshed every this many steps (EP: 5).
        goal_reach_radius: a goal is reached within this xy distance (m).
        goal_reach_delay_s: the next goal activates after the goal has been reached this long.
        feet_edge_min_difficulty: the ``feet_edge`` penalty applies on the rows of at least
            this difficulty (row / (num_rows - 1)). EP's ``_reward_feet_edge`` gates it by
            ``terrain_levels > 3`` on its 10-row grid, i.e. difficulty >= 4/9, the default;
            a row index would never fire on a grid of four rows or fewer.
        max_roll, max_pitch: terminate beyond these angles (rad).
        min_base_height: terminate when the base is this far below the tile origin (m, negative).
        spawn_xy_range: spawn points are jittered by u[-r, r] in x and y (m).
        spawn_yaw_range: initial yaw u[-r, r] (rad).
        num_threads: simulation threads (0: all CPUs).
        torch_threads: intra-op torch threads while the env computes observations and
            rewards (restored afterwards); ``None`` leaves the caller's setting.
        compile_step_math: run the per-step math after the physics (rewards,
            terminations, goals, observations: about a hundred small ops) through
            ``torch.compile`` (:class:`~parkour_torchrl.envs.step_math.StepMath`): one
            fused graph instead of an op launch each, which matters on a GPU. The first
            step compiles (10-25 s); on a 2-core CPU it saved ~0.8 ms of a 30 ms step at
            256 envs (2026-12-17), so it is off by default. (Not TorchRL's own
            ``compile=`` of EnvBase, which compiles the whole step around MuJoCo.)
        depth_camera: a head depth camera per env (off by default): ``True`` for the
            paper's (:class:`~parkour_torchrl.sensors.DepthCameraConfig` defaults), a
            config or a dict of its fields. It adds ``"depth"``: float32 metric z-depth
            (m) of shape ``(num_envs, 1, 120, 160)``, ``far`` (3 m) where nothing is
            within reach. The mount pose and FOV are drawn per episode (paper Table II),
            from a generator of their own, so the camera changes no other draw and no
            physics. A capture is taken every ``update_interval`` (5) policy steps,
            10 Hz, and the frame the policy sees lags one capture, as EP's depth buffer
            feeds the previous one (``legged_robot.py``: ``depth_buffer[:, -2]``); the
            frame is held between captures. At a reset the new episode's first frame
            is captured at once and shown (EP fills its buffer with it).
        backend: the simulator: a name of
            :data:`~parkour_torchrl.sim.backends.BACKENDS` (``"mujoco_batch"``: MuJoCo C
            on CPU threads, float64; ``"mujoco_warp"``: mujoco-warp on ``device``,
            float32), or a :class:`SimBackend` built over
            :func:`~parkour_torchrl.envs.parkour_env.compose_model` of this ``terrain``
            with ``num_envs`` simulations holding
            :data:`~parkour_torchrl.envs.parkour_env.PER_ENV_FIELDS`.
        nconmax: ``mujoco_warp``'s contacts per world, on average over the worlds (one
            array holds them all); ``None``: the backend's default, sized for a fallen
            robot on the terrain pool
            (:data:`~parkour_torchrl.sim.backends.mujoco_warp.DEFAULT_NCONMAX`, 64, or
            mujoco-warp's larger default for height-field models). An overflow drops
            contacts in every world and raises an error naming this setting.
            ``mujoco_batch`` grows its own buffers and ignores it.
        njmax: ``mujoco_warp``'s constraint rows per world (``None``: 192 on box pools,
            mujoco-warp's default on height fields); a world with more is reported
            diverged, with a warning naming this setting. Ignored by ``mujoco_batch``.
        device: where output tensors live; ``"cpu"``, ``"cuda"`` or ``"cuda:<index>"``
            of this machine. With ``mujoco_warp`` the simulation and all of the env's
            tensor work run there too; ``mujoco_batch`` simulates on the CPU and moves
            the outputs.
        seed: seed of the env's generator (randomisation, spawn, curriculum) and, unless
            ``terrain`` names its own, of the terrain. ``None`` draws a fresh seed from
            the OS, as unseeded torch and TorchRL do.

    Attributes:
        reward_terms: the resolved reward terms, name -> ``RewardTerm``, in the order computed.
        termination_terms: the resolved termination terms, name -> ``TerminationTerm``.

    Examples:
        >>> cfg = ParkourEnvConfig(num_envs=4, rewards={"torques": None})
        >>> cfg.num_envs, "torques" in cfg.reward_terms, list(cfg.termination_terms)[0]
        (4, False, 'roll_exceeded')
        >>> cfg.replace(num_envs=8).num_envs
        8
        >>> ParkourEnvConfig.paper().num_envs
        6144
        >>> ParkourEnvConfig(max_pitch=0)
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: max_pitch must be a finite number > 0, got 0
    """

    num_envs: int = field(default=16, metadata=rule(positive_int))
    terrain: TerrainGrid | Mapping | None = None
    robot_mjcf: str | None = None
    rewards: Mapping[str, "float | Mapping[str, Any] | RewardTerm | None"] | None = field(default_factory=dict)
    terminations: Mapping[str, "term_fns.TerminationTerm | None"] | None = field(default_factory=dict)
    clip_reward_at_zero: bool = field(default=True, metadata=rule(boolean))
    termination_penalty: float = field(default=0.0, metadata=rule(finite_number))
    randomization: Randomization | Mapping | None = None
    curriculum: Mapping | bool | None = None
    episode_length_s: float = field(default=go2.EPISODE_LENGTH_S, metadata=rule(positive_number))
    action_delay: bool = field(default=False, metadata=rule(boolean))
    reset_joint_noise: tuple[float, float] | None = go2.RESET_JOINT_NOISE
    random_initial_episode_length: bool = field(default=False, metadata=rule(boolean))
    command_resample_s: float | None = field(default=go2.COMMAND_RESAMPLE_S,
                                             metadata=rule(optional(positive_number)))
    obs_refresh_steps: int = field(default=5, metadata=rule(positive_int))
    goal_reach_radius: float = field(default=0.2, metadata=rule(positive_number))
    goal_reach_delay_s: float = field(default=0.1, metadata=rule(non_negative_number))
    feet_edge_min_difficulty: float = field(default=4 / 9, metadata=rule(non_negative_number))
    max_roll: float = field(default=term_fns.MAX_ROLL, metadata=rule(positive_number))
    max_pitch: float = field(default=term_fns.MAX_PITCH, metadata=rule(positive_number))
    min_base_height: float = field(default=term_fns.MIN_BASE_HEIGHT, metadata=rule(finite_number))
    spawn_xy_range: float = field(default=0.0, metadata=rule(non_negative_number))
    spawn_yaw_range: float = field(default=0.0, metadata=rule(non_negative_number))
    num_threads: int = field(default=0, metadata=rule(non_negative_int))
    torch_threads: int | None = field(default=1, metadata=rule(optional(positive_int)))
    compile_step_math: bool = field(default=False, metadata=rule(boolean))
    depth_camera: "bool | DepthCameraConfig | Mapping | None" = None
    backend: str | SimBackend = "mujoco_batch"
    nconmax: int | None = field(default=None, metadata=rule(optional(positive_int)))
    njmax: int | None = field(default=None, metadata=rule(optional(positive_int)))
    device: torch.device | str | None = None
    seed: int | None = field(default=None, metadata=rule(optional(non_negative_int)))
    reward_terms: dict = field(init=False, repr=False, compare=False)
    termination_terms: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        check_fields(self)  # each field's rule (its metadata), named as a ParkourEnv argument
        if not isinstance(self.backend, SimBackend) and self.backend not in BACKENDS:
            raise ConfigError(f"backend must be one of {BACKENDS} or a SimBackend instance, got {self.backend!r}")
        try:
            randomization = Randomization.from_dict(self.randomization)
            camera = DepthCameraConfig.from_value(self.depth_camera)
        except ValueError as error:  # already names the field: now marked as bad input
            raise ConfigError(str(error)) from None
        set_field = _setter(self)
        set_field("randomization", randomization)
        set_field("depth_camera", camera)
        set_field("terrain", _terrain(self.terrain))
        set_field("curriculum", _curriculum(self.curriculum))
        set_field("reset_joint_noise", _joint_noise(self.reset_joint_noise))
        set_field("device", torch.device("cpu") if self.device is None else resolve_device(self.device))
        set_field("rewards", {} if self.rewards is None else self.rewards)
        set_field("terminations", {} if self.terminations is None else self.terminations)
        rewards = resolve_reward_terms(self.rewards)
        endings = term_fns.resolve_termination_terms(
            self.terminations, term_fns.ep_termination_terms(self.max_roll, self.max_pitch, self.min_base_height))
        context_inputs(rewards, endings)  # two functions under one input name fail here
        set_field("reward_terms", rewards)
        set_field("termination_terms", endings)

    @classmethod
    def paper(cls, **changes: Any) -> "ParkourEnvConfig":
        """The paper's setting (``conf/env/paper.yaml``), with ``changes`` on top.

        EP ``legged_robot_config.py``: 6144 envs on the 10 x 40 grid of the paper's five
        types (0.2 each), EP's roughness on every tile, 20 s episodes, levels 0-5 at the
        start, the paper's Table II randomisation; on mujoco-warp (``device="cuda"``).
        """
        paper = dict(
            num_envs=6144,
            terrain={"num_rows": 10, "num_cols": 40, "types": ("pads", "hurdle", "flat", "step", "gap"),
                     "weights": (0.2, 0.2, 0.2, 0.2, 0.2), "tile_length": 18.0, "tile_width": 4.0,
                     "horizontal_scale": 0.05, "roughness": (0.02, 0.06), "seed": 0},
            curriculum={"max_init_level": 5, "promote_distance_ratio": 0.8, "demote_distance_ratio": 0.4},
            episode_length_s=20.0,
            random_initial_episode_length=True,
            backend="mujoco_warp",
        )
        return cls.from_kwargs(None, **{**paper, **changes})

    @classmethod
    def from_kwargs(cls, config: "ParkourEnvConfig | None" = None, **changes: Any) -> "ParkourEnvConfig":
        """``config`` (or the defaults) with ``changes``, an unknown name failing with a :class:`ConfigError`.

        Examples:
            >>> ParkourEnvConfig.from_kwargs(num_envz=4)
            Traceback (most recent call last):
            ...
            parkour_torchrl.errors.ConfigError: ParkourEnv has no setting 'num_envz'; expected some of ['action_delay', 'backend', 'clip_reward_at_zero', 'command_resample_s', 'compile_step_math', 'curriculum', 'depth_camera', 'device', 'episode_length_s', 'feet_edge_min_difficulty', 'goal_reach_delay_s', 'goal_reach_radius', 'max_pitch', 'max_roll', 'min_base_height', 'nconmax', 'njmax', 'num_envs', 'num_threads', 'obs_refresh_steps', 'random_initial_episode_length', 'randomization', 'reset_joint_noise', 'rewards', 'robot_mjcf', 'seed', 'spawn_xy_range', 'spawn_yaw_range', 'termination_penalty', 'terminations', 'terrain', 'torch_threads']
        """
        known = {f.name for f in dataclasses.fields(cls) if f.init}
        for name in changes:
            if name not in known:
                raise ConfigError(f"ParkourEnv has no setting {name!r}; expected some of {sorted(known)}")
        if config is None:
            return cls(**changes)
        if not isinstance(config, cls):
            raise ConfigError(f"config must be a ParkourEnvConfig, got {type(config).__name__}")
        return dataclasses.replace(config, **changes) if changes else config

    def replace(self, **changes: Any) -> "ParkourEnvConfig":
        """A copy with ``changes`` (checked again)."""
        return type(self).from_kwargs(self, **changes)

    def to_kwargs(self) -> dict[str, Any]:
        """The fields as ``ParkourEnv`` keyword arguments (``ParkourEnv(**cfg.to_kwargs())`` is ``ParkourEnv(config=cfg)``)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}


def _setter(instance: Any):
    """A setter of the fields of a frozen dataclass, for its own ``__post_init__`` (as dataclasses document)."""
    return lambda name, value: object.__setattr__(instance, name, value)
