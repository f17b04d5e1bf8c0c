"""Expert analysis of a MoE checkpoint (teacher or student): utilisation, gates along a box trial, gradient attribution.

    python recipes/analyze_experts.py checkpoint=outputs/ppo_teacher/moe/<time>/checkpoints/last.pt
    python recipes/analyze_experts.py checkpoint=<path> num_envs=64 seconds=5 box_height=0.24 levels=spread
    python recipes/analyze_experts.py checkpoint=outputs/student/<time>/checkpoints/last.pt

A student checkpoint (``recipes/student.py``) is analysed on its camera env with the
deploy-mode depth pipeline, as ``recipes/evaluate.py`` runs it: its perception latent
is the depth latent.

The paper's analysis of its MoE actor (Sec. IV, Fig. 4), on the checkpoint's own
training env (its saved ``config.env``) and on the 32 cm box course
(:func:`~parkour_torchrl.terrain.make_box_course`), with deterministic actions
(:func:`parkour_torchrl.eval.expert_rollout.record_rollout`):

* ``utilisation.png``: each expert's share of the routed tokens, overall and per
  terrain type, on a rollout of ``seconds`` in every env of the training env;
* ``gate_series.png``: each expert's gate per step during the box trial, under the
  feet's contact phases (raw simulator contacts), for the robot that got farthest
  (Fig. 4a), with the autocorrelation of each gate at the gait period; each trial is
  judged by :func:`~parkour_torchrl.eval.box_benchmark.box_trial_outcome`;
* ``attribution.png`` and ``attribution_rollout.png``: each expert's mean ``|d gate /
  d input|`` per component of the 591-wide actor input, on the box trial's steps (the
  paper's playback of its trial, Fig. 4b) and on a sample of the rollout's, next to the
  same for the clean router probability (module docstring of ``eval/experts.py``);
* ``experts.json``: every number behind the figures; a Markdown summary on stdout.

Bad input (a missing or unreadable checkpoint, a checkpoint whose actor has no MoE, a
value out of range, an unknown option) exits with one line on stderr and status 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import TransformedEnv

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.configs import RECIPE_SECTIONS, AnalyzeExpertsConfig, field_names, register_configs
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.expert_reports import (
    attribution_markdown,
    periodicity_markdown,
    plot_attribution,
    plot_gate_series,
    plot_utilisation,
    utilisation_markdown,
)
from parkour_torchrl.eval.expert_rollout import record_rollout
from parkour_torchrl.eval.experts import (
    attribution_by_component,
    find_sparse_moe,
    gate_attribution,
    gate_periodicity,
    utilisation_report,
)
from parkour_torchrl.eval.box_benchmark import FACE_MARGIN, TrialRecord, box_trial_outcome
from parkour_torchrl.eval.locomotion import spread_levels, training_env_kwargs
from parkour_torchrl.modules.student import StudentModel, student_env_transforms
from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms
from parkour_torchrl.terrain import NUM_GOALS, make_box_course
from parkour_torchrl.utils.hydra_app import register_recipe_help, sweep_job
from parkour_torchrl.utils import exit_on_config_error, load_checkpoint, resolve_device

PROGRAM = "analyze_experts"


def check_options(overrides: list[str], allowed: list[str]) -> None:
    """Refuses a command-line option the config does not have, in one line (Hydra's own message takes five).

    Raises:
        ConfigError: naming the option and the allowed ones.

    Examples:
        >>> check_options(["seconds=2", "hydra.run.dir=/tmp/x"], ["seconds"])
        >>> check_options(["secs=2"], ["seconds"])
        Traceback (most recent call last):
        ...
        parkour_torchrl.errors.ConfigError: unknown option 'secs' (in 'secs=2'); allowed: seconds
    """
    for override in overrides:
        if override.startswith("-") or "=" not in override:
            continue  # Hydra's own flags (--help, -m) and its errors for the rest
        key = override.split("=", 1)[0].lstrip("+~").split(".", 1)[0].split("/", 1)[0]
        if key != "hydra" and key not in allowed:
            raise ConfigError(f"unknown option {key!r} (in {override!r}); allowed: {', '.join(allowed)}")


def _load_moe_policy(path: str, device: torch.device, noise: bool, seed: int) -> tuple[dict, Any, torch.nn.Module, Any]:
    """The checkpoint, its model (a teacher or a student), the actor network holding the MoE, its env transforms."""
    checkpoint = load_checkpoint(path)
    if (checkpoint.get("model_config") or {}).get("kind") == "student":
        model = StudentModel.from_checkpoint(path, map_location=device)

        def transforms() -> Any:  # the robot's depth: the deploy pipeline (as recipes/evaluate.py)
            return student_env_transforms(model, noise=noise, depth_mode="deploy", depth_seed=seed)
    else:
        model = TeacherModel.from_checkpoint(path, map_location=device)

        def transforms() -> Any:
            return teacher_env_transforms(noise=noise)
    actor_net = getattr(model.actor, "net", model.actor)
    try:
        find_sparse_moe(actor_net)
    except ConfigError:
        raise ConfigError(f"checkpoint {path} holds a {model.name!r} actor without a SparseMoE; the expert "
                          "analysis needs a MoE actor (a checkpoint of recipes/ppo_teacher.py model=moe, "
                          "or of its student)") from None
    return checkpoint, model, actor_net, transforms


def _first_time(reached: torch.Tensor, dt: float) -> float | None:
    hits = reached.nonzero()
    return None if hits.numel() == 0 else float(hits[0, 0] + 1) * dt


def analyze(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Analyses ``cfg.checkpoint``: writes the PNGs and ``experts.json`` to ``run_dir``, returns the JSON's dict."""
    AnalyzeExpertsConfig.from_config(cfg)  # every check, before anything is loaded or built
    device = resolve_device(cfg.device)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    checkpoint, model, actor_net, transforms = _load_moe_policy(cfg.checkpoint, device, cfg.noise, cfg.seed)
    kind = "student" if isinstance(model, StudentModel) else "teacher"
    _, moe = find_sparse_moe(actor_net)
    env_kwargs = training_env_kwargs(checkpoint, path=cfg.checkpoint)
    if cfg.num_envs is not None:
        env_kwargs["num_envs"] = cfg.num_envs
    # one whole episode of the requested length from step 0 (as recipes/evaluate.py)
    env_kwargs["episode_length_s"] = max(float(env_kwargs.get("episode_length_s", 0.0)), cfg.seconds, cfg.box_seconds)
    env_kwargs["random_initial_episode_length"] = False

    def make_env(**overrides: Any) -> TransformedEnv:
        return TransformedEnv(ParkourEnv(device=device, seed=cfg.seed, **{**env_kwargs, **overrides}),
                              transforms())

    # --- utilisation on the training env
    env = make_env()
    try:
        if cfg.levels == "spread":
            spread_levels(env)
        dt = float(env.base_env.dt)
        rollout = record_rollout(env, model.policy, actor_net, steps=max(1, round(cfg.seconds / dt)), seed=cfg.seed,
                                 noise=cfg.noise, progress=True, desc="training env")
    finally:
        env.close()
    valid = rollout["valid"]
    types = rollout["terrain_type"]
    token_types = [types[e] for _, e in valid.nonzero().tolist()]
    utilisation = utilisation_report(rollout["gates"][valid], token_types, dead_fraction=cfg.dead_fraction)
    rollout_periodicity = gate_periodicity(rollout["gates"], rollout["contacts"], dt, valid=valid)

    # --- the box trial
    course = make_box_course(cfg.box_height)
    box_env = make_env(terrain=course, num_envs=cfg.box_envs)
    try:
        trial = record_rollout(box_env, model.policy, actor_net, steps=max(1, round(cfg.box_seconds / dt)),
                               seed=cfg.seed, noise=cfg.noise, progress=True, desc="box trial")
    finally:
        box_env.close()
    x = trial["base_pos"][..., 0]
    x0, x1 = course.box_extent[0], course.box_extent[1]
    progress = torch.where(trial["valid"], x, torch.full_like(x, -torch.inf)).amax(0)
    outcomes = []
    for e in range(cfg.box_envs):
        steps = int(trial["valid"][:, e].sum())
        record = TrialRecord(trial["base_pos"][:steps, e], trial["foot_pos"][:steps, e], trial["contacts"][:steps, e],
                             fell=bool(trial["fell"][e]),
                             final_goal_reached=bool((trial["goal_index"][:steps, e] >= NUM_GOALS).any()))
        outcomes.append(box_trial_outcome(course, record, dt=dt, time_limit=trial["steps"] * dt))
    foot_reach = trial["foot_pos"][..., 0].amax(-1).where(trial["valid"], -torch.inf).amax(0)
    chosen = int(progress.argmax())
    length = int(trial["valid"][:, chosen].sum())
    foot_x = trial["foot_pos"][:length, chosen, :, 0].amax(-1)
    events = {"a foot at the box": _first_time(foot_x >= x0 - FACE_MARGIN, dt),
              "base over the box": _first_time(x[:length, chosen] >= x0, dt),
              "base past the box": _first_time(x[:length, chosen] >= x1, dt)}
    gates = trial["gates"][:length, chosen]
    contacts = trial["contacts"][:length, chosen]
    trial_periodicity = gate_periodicity(gates, contacts, dt)

    # --- gradient attribution: the trial's steps (the paper's playback) and a sample of the rollout's
    trial_inputs = trial["inputs"][trial["valid"]]
    rollout_inputs = rollout["inputs"][valid]
    if cfg.attribution_tokens is not None and rollout_inputs.shape[0] > cfg.attribution_tokens:
        pick = torch.randperm(rollout_inputs.shape[0], generator=torch.Generator().manual_seed(cfg.seed))
        rollout_inputs = rollout_inputs[pick[: cfg.attribution_tokens]]
    attributions = {}
    for label, inputs in (("box_trial", trial_inputs), ("training_env", rollout_inputs)):
        raw = gate_attribution(actor_net, inputs, targets=("gate", "prob"), progress=True)
        attributions[label] = {"num_tokens": raw["num_tokens"],
                               **{t: {"by_component": attribution_by_component(raw[t]["per_column"]),
                                      "tokens": raw[t]["tokens"], "per_column": raw[t]["per_column"]}
                                  for t in ("gate", "prob")}}

    # --- figures, JSON, summary
    iteration = checkpoint.get("iteration")
    name = f"{'student of a ' if kind == 'student' else ''}{model.name} after " \
           f"{'?' if iteration is None else iteration + 1} iterations"
    figures = {
        "utilisation": plot_utilisation(utilisation, run_dir / "utilisation.png",
                                        title=f"{name}: expert utilisation, {valid.sum()} steps of "
                                              f"{len(types)} envs"),
        "gate_series": plot_gate_series(gates, contacts, dt, run_dir / "gate_series.png", events={
            k: v for k, v in events.items() if v is not None},
            title=f"{name}: gates on the {100 * cfg.box_height:.0f} cm box course (robot {chosen})"),
    }
    for label, file in (("box_trial", "attribution.png"), ("training_env", "attribution_rollout.png")):
        a = attributions[label]
        figures[f"attribution_{label}"] = plot_attribution(
            {t: a[t]["by_component"] for t in ("gate", "prob")}, run_dir / file,
            title=f"{name}: gate attribution, {a['num_tokens']} steps of the {label.replace('_', ' ')}")
    report = {
        "checkpoint": str(Path(cfg.checkpoint).resolve()), "iteration": iteration, "model": model.name, "kind": kind,
        "num_experts": moe.num_experts, "top_k": moe.top_k, "dt": dt,
        "config": OmegaConf.to_container(cfg, resolve=True),
        "utilisation": utilisation,
        "training_env": {"num_envs": len(types), "levels": cfg.levels, "steps": rollout["steps"],
                         "terrain_type": types, "terrain_row": rollout["terrain_row"],
                         "periodicity": rollout_periodicity},
        "box_trial": {"box_height": cfg.box_height, "box_x": [x0, x1], "num_envs": cfg.box_envs,
                      "plotted_env": chosen, "steps_plotted": length, "max_base_x": progress.tolist(),
                      "max_foot_x": foot_reach.tolist(),
                      "outcomes": outcomes,
                      "events_s": events, "periodicity": trial_periodicity,
                      "gates": gates.tolist(), "contacts": contacts.int().tolist()},
        "attribution": attributions,
        "figures": {k: str(v) for k, v in figures.items()},
    }
    out = run_dir / "experts.json"
    out.write_text(json.dumps(report, indent=1))
    print(f"# Expert analysis: {name} ({cfg.checkpoint})\n")
    print(f"## Utilisation: {valid.sum()} steps of {len(types)} envs of the training env, {cfg.seconds:g} s, "
          f"levels {cfg.levels}, seed {cfg.seed}\n")
    print(utilisation_markdown(utilisation))
    reached = ", ".join(f"{k} at {v:.2f} s" for k, v in events.items() if v is not None) or "never reached the box"
    print(f"\n## Box trial ({100 * cfg.box_height:.0f} cm): robot {chosen} of {cfg.box_envs}, {length * dt:.2f} s, "
          f"base x up to {progress[chosen]:.2f} m, a foot up to {float(foot_x.max()):.2f} m "
          f"(box {x0:g}-{x1:g} m): {reached}; all four feet on top in {sum(o['reached_top'] for o in outcomes)}, "
          f"success in {sum(o['success'] for o in outcomes)}, falls in {sum(o['fell'] for o in outcomes)} "
          f"of {cfg.box_envs} trials\n")
    print(periodicity_markdown(trial_periodicity))
    p = rollout_periodicity
    if p["gait_period_steps"] is not None:
        print(f"\nTraining env, pooled over the envs: gait period {p['gait_period_s']:.2f} s, gate autocorrelation "
              f"there: max {max(p['acf_at_gait_period']):.2f}, median "
              f"{sorted(p['acf_at_gait_period'])[len(p['acf_at_gait_period']) // 2]:.2f}")
    for label in ("box_trial", "training_env"):
        a = attributions[label]
        print(f"\n## Attribution on the {label.replace('_', ' ')} ({a['num_tokens']} steps)\n")
        for t, what in (("gate", "the gate G_i, over the steps that select expert i (paper Fig. 4b)"),
                        ("prob", "the clean router probability, over all steps")):
            print(f"mean |d {t} / d input| per component, {what}:\n")
            print(attribution_markdown(a[t]["by_component"]) + "\n")
    print(f"\nwrote {out} and {', '.join(Path(v).name for v in figures.values())}")
    return report


register_configs()  # base_analyze_experts, AnalyzeExpertsConfig's defaults, which conf/analyze_experts.yaml builds on
register_recipe_help(__doc__, RECIPE_SECTIONS["analyze_experts"])  # its --help (conf/hydra/help/recipe.yaml)


@hydra.main(config_path="../conf", config_name="analyze_experts", version_base="1.3")
@sweep_job  # under -m, bad input fails its own job and the sweep goes on
def main(cfg: DictConfig) -> None:
    with exit_on_config_error(PROGRAM):
        analyze(cfg, HydraConfig.get().runtime.output_dir)


if __name__ == "__main__":
    with exit_on_config_error(PROGRAM):  # before Hydra, whose message for an unknown key takes five lines
        check_options(sys.argv[1:], list(field_names(AnalyzeExpertsConfig)))
    main()
