"""Deterministic locomotion evaluation: how far each robot walks forward, and whether it falls.

:func:`evaluate_locomotion` runs every env of a :class:`~parkour_torchrl.envs.ParkourEnv`
for one episode from a seeded reset with the policy's mean action, and reports per env
and in the mean: the forward distance, whether the episode ended by a fall, the time
survived and the goals reached, with the terrain type and difficulty row of each env.
:func:`locomotion_table` puts several such results (a policy and the standing robot of
:func:`~parkour_torchrl.eval.baseline.zero_action_policy`) side by side as Markdown.
:func:`training_env_kwargs` recovers a training run's env from its checkpoint, so that a
policy is judged on the env it was trained on.

Definitions, as ParkourEnv's episodes end (``envs/parkour_env.py``, ``ParkourEnv._step``;
``envs/terminations.py``):

* **fall**: the episode ended ``terminated`` (roll or pitch past the limits, the base
  below the tile's ground by more than ``min_base_height``, or a diverged simulation). A
  time-out or passing the last goal is ``truncated`` and is not a fall.
* **forward distance**: the base's displacement along +x, the length of every tile
  (``TileLayout.length``) along which its goals lie, from the spawn point to where the
  episode ended (the fall, the time-out, the last goal) or to where the robot stands after
  ``seconds``. ``ParkourEnv``'s own ``episode_distance`` (what its curriculum promotes by)
  is the xy norm instead, which counts walking sideways or backwards as progress.
* **time survived**: policy steps of the episode x ``env.dt``; ``seconds`` for an episode
  still running at the end.
* **edge violations**: the feet in contact standing on an edge cell of the terrain
  (``TerrainGrid.edge_at``), summed over the episode's steps: what the ``feet_edge``
  reward term counts (EP ``_reward_feet_edge``), but on every row (the term itself applies
  from ``feet_edge_min_difficulty``, EP's rows above 3 of 10, and the small preset drops it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from parkour_torchrl.envs.diagnostics import DIAGNOSTICS_KEY
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.rollout import EvalStep, diagnostics_on, evaluation_mode, parkour_base_env, rollout

__all__ = [
    "LEVELS",
    "LOCOMOTION_METRICS",
    "evaluate_locomotion",
    "locomotion_table",
    "spread_levels",
    "summarize_locomotion",
    "training_env_kwargs",
]

#: Where :func:`evaluate_locomotion` puts the envs: ``"initial"`` as the env was built
#: (its curriculum's initial levels, e.g. every env on row 0 for ``conf/env/small.yaml``),
#: ``"spread"`` over every difficulty row of its column (:func:`spread_levels`).
LEVELS: tuple[str, ...] = ("initial", "spread")

#: Per-env figures averaged by :func:`summarize_locomotion` (``fell`` averages to the fall fraction).
LOCOMOTION_METRICS: tuple[str, ...] = ("forward_distance", "fell", "time_survived", "goals_reached", "edge_violations")


def spread_levels(env: Any) -> None:
    """Places each column's envs on the difficulty rows in turn, 0, 1, ..., ``num_rows - 1``, 0, ...

    Columns (terrain types) stay as the env assigned them (EP's contiguous blocks), so
    with at least ``num_rows`` envs per column every tile of the grid is visited, the
    same ones for every seed. Every env is re-placed (a reset).

    Args:
        env: a :class:`~parkour_torchrl.envs.ParkourEnv` (or a ``TransformedEnv`` around one).

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> env = ParkourEnv(num_envs=6, terrain={"num_rows": 2, "num_cols": 2}, num_threads=1, seed=0,
        ...                  curriculum={"max_init_level": 0})
        >>> spread_levels(env)
        >>> env.terrain_cols.tolist(), env.terrain_levels.tolist()
        ([0, 0, 0, 1, 1, 1], [0, 1, 0, 0, 1, 0])
    """
    base = parkour_base_env(env)
    cols = base.terrain_cols
    rows = torch.zeros_like(cols)
    for col in cols.unique():
        members = (cols == col).nonzero().squeeze(-1)
        rows[members] = torch.arange(members.numel(), device=rows.device) % base.terrain.num_rows
    state = base.curriculum_state_dict()
    state["rows"] = rows
    base.load_curriculum_state_dict(state)


def evaluate_locomotion(
    env: EnvBase | Callable[[], EnvBase],
    policy: Callable[[TensorDictBase], TensorDictBase],
    *,
    seconds: float = 10.0,
    seed: int = 0,
    levels: str = "initial",
    noise: bool = False,
    progress: bool = False,
    desc: str = "evaluate",
    observer: Callable[[EvalStep], None] | None = None,
) -> dict[str, Any]:
    """Runs one episode of ``seconds`` in every env with deterministic actions; forward distance and falls.

    The env is seeded (``env.set_seed(seed)``) and reset once; the policy then acts with
    its mode (TorchRL's ``ExplorationType.DETERMINISTIC``: the Gaussian's mean for the
    teacher's ``ProbabilisticActor``; modules in eval mode, so the MoE adds no routing
    noise) until every env's first episode has ended or ``seconds`` have passed. An
    env is counted up to its first end only: the env is not reset after it, and later
    steps of that env are ignored. The curriculum is switched off for the evaluation,
    so no env changes row, and observation noise is off unless ``noise``.

    Envs are evaluated where ``levels`` puts them: ``"initial"`` keeps the env as built
    (its curriculum's initial rows, columns in EP's even blocks: the training env as it
    is configured, e.g. every env on row 0 with ``conf/env/small.yaml``);
    ``"spread"`` cycles each column's envs through the rows (:func:`spread_levels`).

    Pass a factory (``lambda: TransformedEnv(ParkourEnv(..., seed=s), ...)``) to judge
    several policies under identical conditions: each gets a fresh env, so the sampled
    physics, commands and the push schedule (which follows the env's step count since it
    was built) are the same for all. A given env instance is used as it is and left on
    its levels; an episode that its ``episode_length_s`` cuts short of ``seconds`` ends by
    time-out (not a fall). Every episode starts at step 0, also in an env built with
    ``random_initial_episode_length`` (an unseeded reset first takes that random start).

    Args:
        env: a ParkourEnv, a ``TransformedEnv`` around one with the transforms the
            policy reads (the teacher: ``teacher_env_transforms(noise=False)``), or a
            zero-argument factory of one (built here, closed afterwards).
        policy: reads the env's tensordict and writes ``"action"``; e.g.
            ``TeacherModel.policy``, :func:`~parkour_torchrl.eval.baseline.zero_action_policy`.
        seconds: episode length evaluated (s); rounded to whole policy steps.
        seed: seeds the env (randomisation, commands, pushes) and, with ``noise``, the
            noise transforms.
        levels: one of :data:`LEVELS`.
        noise: keep the env's stochastic transforms on (seeded with ``seed``).
        progress: show a tqdm bar over the policy steps.
        desc: the bar's label.
        observer: called with an :class:`~parkour_torchrl.eval.rollout.EvalStep` after
            every policy step (traces for the box benchmark, video frames); the env's
            ``"diagnostics"`` are on (:func:`~parkour_torchrl.eval.rollout.diagnostics_on`).

    Returns:
        A JSON-ready dict: ``seconds``, ``seed``, ``levels``, ``num_envs``, ``dt``,
        ``diverged`` (simulations that diverged, counted as falls by the env),
        ``per_env`` (lists over the envs: ``forward_distance`` m, ``fell``,
        ``time_survived`` s, ``goals_reached``, ``edge_violations``, ``end`` one of ``"fall"``, ``"goals"``,
        ``"time_out"``, ``"running"``, ``terrain_type``, ``terrain_row``,
        ``terrain_col``), and :func:`summarize_locomotion` of it: ``mean`` over all envs
        and ``by_terrain_type``.

    Examples:
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.eval import zero_action_policy
        >>> flat = {"num_rows": 1, "num_cols": 2, "types": ["flat"], "weights": [1.0]}
        >>> result = evaluate_locomotion(lambda: ParkourEnv(num_envs=2, terrain=flat, num_threads=1, seed=0),
        ...                              zero_action_policy(), seconds=0.5)
        >>> result["mean"]["fall_fraction"], result["mean"]["time_survived"], result["per_env"]["terrain_type"]
        (0.0, 0.5, ['flat', 'flat'])
        >>> abs(result["mean"]["forward_distance"]) < 0.05
        True
    """
    if not (isinstance(seconds, (int, float)) and not isinstance(seconds, bool) and math.isfinite(seconds)
            and seconds > 0):
        raise ConfigError(f"seconds must be a finite number > 0, got {seconds!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
    if levels not in LEVELS:
        raise ConfigError(f"levels must be one of {LEVELS}, got {levels!r}")
    owned = not isinstance(env, EnvBase)
    if owned:
        env = env()
    try:
        return _evaluate(env, policy, seconds=float(seconds), seed=seed, levels=levels, noise=noise,
                         progress=progress, desc=desc, observer=observer)
    finally:
        if owned:
            env.close()


class _Tally:
    """The per-env figures of :func:`evaluate_locomotion`, kept as an observer of :func:`rollout`.

    Every figure lives where the env's outputs do (e.g. cuda:0) and none is read back
    per step.
    """

    def __init__(self, spawn_x: torch.Tensor, steps: int) -> None:
        self.spawn_x, self.last_x = spawn_x, spawn_x.clone()
        n, dev = spawn_x.shape[0], spawn_x.device
        self.fell = torch.zeros(n, dtype=torch.bool, device=dev)
        self.ended = torch.zeros(n, dtype=torch.bool, device=dev)
        self.reached_goals = torch.zeros(n, dtype=torch.bool, device=dev)
        self.survived_steps = torch.full((n,), steps, dtype=torch.long, device=dev)
        self.goals = torch.zeros(n, dtype=torch.long, device=dev)
        self.edge_violations = torch.zeros(n, dtype=torch.long, device=dev)

    def __call__(self, step: EvalStep) -> None:
        from parkour_torchrl.terrain import NUM_GOALS

        d, active, n = step.diagnostics, step.active, self.spawn_x.shape[0]
        on_edge = d["foot_contact_filtered"] & d["feet_on_edge"]
        self.edge_violations += torch.where(active, on_edge.sum(-1), 0)
        x = d["base_pos"][:, 0]
        # a diverged simulation (NaN state) keeps its last finite position
        self.last_x = torch.where(active & torch.isfinite(x), x, self.last_x)
        goal_index = d["goal_index"][:, 0]
        self.goals = torch.where(active, goal_index, self.goals)
        first_end = active & step.td.get(("next", "done")).reshape(n)
        self.fell |= first_end & step.td.get(("next", "terminated")).reshape(n)
        self.reached_goals |= first_end & (goal_index >= NUM_GOALS)
        self.survived_steps = torch.where(first_end, torch.full_like(self.survived_steps, step.step),
                                          self.survived_steps)
        self.ended |= first_end


def _evaluate(env: EnvBase, policy: Callable, *, seconds: float, seed: int, levels: str, noise: bool,
              progress: bool, desc: str, observer: Callable[[EvalStep], None] | None) -> dict[str, Any]:
    from parkour_torchrl.terrain import NUM_GOALS
    from parkour_torchrl.transforms import set_noise_seed

    base = parkour_base_env(env)
    n, dt = base.num_envs, float(base.dt)
    steps = max(1, round(seconds / dt))
    diverged_before = base.num_diverged
    saved_levels = base.curriculum_state_dict() if levels == "spread" else None
    with evaluation_mode(env, policy, noise=noise), diagnostics_on(env):
        # The first reset after construction may start each env at a random step of its
        # episode (ParkourEnv's random_initial_episode_length, rsl_rl's init_at_random_ep_len):
        # this one takes it, so the evaluated episode, from the seeded reset, starts at step 0.
        env.reset()
        env.set_seed(seed)
        if levels == "spread":
            spread_levels(base)
        if noise:
            set_noise_seed(env, seed)
        td = env.reset()
        tally = _Tally(td.get((DIAGNOSTICS_KEY, "base_pos"))[:, 0].clone(), steps)  # the spawn points
        rows, cols = base.terrain_levels, base.terrain_cols
        rollout(env, policy, td, steps, observers=[tally] + ([] if observer is None else [observer]),
                progress=progress, desc=desc)
        if saved_levels is not None:
            base.load_curriculum_state_dict(saved_levels)
    end = ["fall" if f else "goals" if g else "time_out" if e else "running"
           for f, g, e in zip(tally.fell.tolist(), tally.reached_goals.tolist(), tally.ended.tolist())]
    types = base.terrain.col_types
    per_env = {
        "forward_distance": (tally.last_x - tally.spawn_x).tolist(),
        "fell": tally.fell.tolist(),
        "time_survived": (tally.survived_steps.double() * dt).tolist(),
        "goals_reached": tally.goals.clamp(max=NUM_GOALS).tolist(),
        "edge_violations": tally.edge_violations.tolist(),
        "end": end,
        "terrain_type": [types[c] for c in cols.tolist()],
        "terrain_row": rows.tolist(),
        "terrain_col": cols.tolist(),
    }
    return {
        "seconds": steps * dt, "seed": seed, "levels": levels, "noise": noise, "num_envs": n, "dt": dt,
        "diverged": base.num_diverged - diverged_before,
        "per_env": per_env,
        **summarize_locomotion(per_env),
    }


def _means(per_env: Mapping[str, Sequence], index: Sequence[int]) -> dict[str, float]:
    out: dict[str, float] = {"num_envs": len(index)}
    for name in (m for m in LOCOMOTION_METRICS if m in per_env):  # results of older versions lack some
        values = [float(per_env[name][i]) for i in index]
        out["fall_fraction" if name == "fell" else name] = sum(values) / len(values)
    return out


def summarize_locomotion(per_env: Mapping[str, Sequence]) -> dict[str, Any]:
    """Means of the per-env figures (:data:`LOCOMOTION_METRICS`), over all envs and per terrain type.

    Args:
        per_env: the ``per_env`` lists of :func:`evaluate_locomotion`.

    Returns:
        ``{"mean": {...}, "by_terrain_type": {type: {...}}}``, each holding ``num_envs``,
        ``forward_distance``, ``fall_fraction``, ``time_survived``, ``goals_reached`` and
        ``edge_violations`` (those of :data:`LOCOMOTION_METRICS` that ``per_env`` holds);
        the types in the order they first appear.

    Examples:
        >>> per_env = {"forward_distance": [1.0, 0.0, 2.0], "fell": [False, True, False],
        ...            "time_survived": [10.0, 2.0, 10.0], "goals_reached": [1, 0, 2],
        ...            "terrain_type": ["box", "gap", "box"]}
        >>> s = summarize_locomotion(per_env)
        >>> s["mean"]["fall_fraction"], s["by_terrain_type"]["box"]["forward_distance"]
        (0.3333333333333333, 1.5)
    """
    types = list(per_env["terrain_type"])
    return {
        "mean": _means(per_env, range(len(types))),
        "by_terrain_type": {t: _means(per_env, [i for i, u in enumerate(types) if u == t]) for t in dict.fromkeys(types)},
    }


def locomotion_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """A Markdown table of several :func:`evaluate_locomotion` results, overall then per terrain type.

    Args:
        results: label (e.g. ``"policy"``, ``"zero actions"``) -> result.

    Examples:
        >>> per_env = {"forward_distance": [0.5, 0.1], "fell": [False, True], "time_survived": [10.0, 3.0],
        ...            "goals_reached": [1, 0], "terrain_type": ["box", "gap"]}
        >>> print(locomotion_table({"policy": summarize_locomotion(per_env)}))
        | terrain | actions | envs | forward distance (m) | falls | time survived (s) | goals reached |
        |---|---|---:|---:|---:|---:|---:|
        | all | policy | 2 | 0.30 | 50% | 6.5 | 0.50 |
        | box | policy | 1 | 0.50 | 0% | 10.0 | 1.00 |
        | gap | policy | 1 | 0.10 | 100% | 3.0 | 0.00 |
    """
    lines = ["| terrain | actions | envs | forward distance (m) | falls | time survived (s) | goals reached |",
             "|---|---|---:|---:|---:|---:|---:|"]

    def row(terrain: str, label: str, m: Mapping[str, float]) -> str:
        return (f"| {terrain} | {label} | {m['num_envs']} | {m['forward_distance']:.2f} | "
                f"{100 * m['fall_fraction']:.0f}% | {m['time_survived']:.1f} | {m['goals_reached']:.2f} |")

    for label, result in results.items():
        lines.append(row("all", label, result["mean"]))
    terrains = dict.fromkeys(t for result in results.values() for t in result["by_terrain_type"])
    for terrain in terrains:
        for label, result in results.items():
            if terrain in result["by_terrain_type"]:
                lines.append(row(terrain, label, result["by_terrain_type"][terrain]))
    return "\n".join(lines)


def training_env_kwargs(checkpoint: Mapping[str, Any], *, path: Any = None) -> dict[str, Any]:
    """The ``ParkourEnv`` keyword arguments of the run that wrote ``checkpoint`` (its ``config["env"]`` less ``name``).

    A terrain without its own ``seed`` takes the run's ``seed``, as ``ParkourEnv`` gave
    it in training, so that the grid is the one trained on whatever seed the env gets.
    The run's ``imports`` (its own terrain types) are imported first.

    Args:
        checkpoint: a checkpoint dict written by a recipe (``load_checkpoint``).
        path: the checkpoint's path, for the error message.

    Raises:
        ConfigError: the checkpoint has no saved env configuration.

    Examples:
        >>> ckpt = {"config": {"seed": 3, "env": {"name": "small", "num_envs": 8, "terrain": {"num_rows": 2}}}}
        >>> training_env_kwargs(ckpt)
        {'num_envs': 8, 'terrain': {'num_rows': 2, 'seed': 3}}
    """
    config = checkpoint.get("config")
    if not isinstance(config, Mapping) or not isinstance(config.get("env"), Mapping):
        where = f" {path}" if path is not None else ""
        raise ConfigError(f"checkpoint{where} has no saved config['env'] to rebuild the training env from "
                          "(checkpoints written by recipes/ppo_teacher.py have one)")
    from parkour_torchrl.utils.imports import import_modules

    import_modules(config.get("imports"))  # the run's own terrain types, registered on import
    kwargs = {k: v for k, v in dict(config["env"]).items() if k != "name"}
    terrain = kwargs.get("terrain")
    if isinstance(terrain, Mapping) and terrain.get("seed") is None and "seed" in config:
        kwargs["terrain"] = {**terrain, "seed": config["seed"]}
    return kwargs
