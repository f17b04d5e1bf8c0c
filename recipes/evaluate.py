"""Deterministic evaluation of a teacher or student checkpoint against a standing robot (zero actions).

    python recipes/evaluate.py checkpoint=outputs/ppo_teacher/moe/<time>/checkpoints/last.pt
    python recipes/evaluate.py checkpoint=<path> suite=[box] trials=50 box_height=0.1 --video
    python recipes/evaluate.py checkpoint=<path> suite=[locomotion] num_envs=256 seconds=20 levels=spread
    python recipes/evaluate.py checkpoint=outputs/student/<time>/checkpoints/last.pt trials=8

Three evaluations (``suite``), each of every policy and of zero actions on identical fresh
envs (same seed: same physics, commands, pushes and noise), with the policy's mean action:

* ``locomotion``: the checkpoint's training env (its saved ``config.env``; ``num_envs``
  and ``levels`` overridable) for one episode of ``seconds``
  (:func:`parkour_torchrl.eval.evaluate_locomotion`): forward distance, falls, time
  survived, goals reached, overall and per terrain type.
* ``parkour``: the training grid with ``per_tile`` envs on every tile
  (:func:`parkour_torchrl.eval.evaluate_parkour`): goals reached of 8, falls, edge
  violations and forward speed per terrain type x difficulty row.
* ``box``: ``trials`` trials on ``make_box_course(box_height)``
  (:func:`parkour_torchrl.eval.run_box_benchmark`) with the run's randomisation and the
  deployment's observation noise (``disable_noise=true``: without): success (on top, then
  down on the far side at the final goal within ``box_time_limit``) with its 95% Wilson
  interval, all four feet on top, falls, scrambling time.

A student checkpoint (``recipes/student.py``) is evaluated on its camera env (deploy-mode
depth pipeline) together with the teacher it stores, the same student with a constant
depth image (does it use its camera?) and zero actions. ``baselines=false`` leaves out the
teacher and zero actions, which are the same for every snapshot of a run at one seed:

    python recipes/evaluate.py checkpoint=<run>/checkpoints/iter_001000.pt suite=[parkour] baselines=false

Prints a Markdown table per evaluation (with tqdm bars while it runs) and writes to the
run directory ``evaluation.json`` (everything), ``locomotion.json`` (the locomotion
evaluation alone, as before), ``parkour.png`` (heat maps), ``box.png`` (bar charts) and,
with ``video=true`` (or ``--video``), ``box_trial.mp4``: the first policy's box trial
``video_trial`` (default the first) to its end, from a chase camera, with the depth
image and the MoE gates beside it when the policy has them (``MUJOCO_GL=egl`` without a
display). ``evaluation.json`` is written before the first suite and again after each
(``completed`` lists the suites it holds), so a suite that fails, or Ctrl-C (or SIGTERM;
exit status 130 or 143), leaves the others' results. Bad input (a missing or unreadable
checkpoint, a value out of range, an unknown option, a run folder that cannot be written)
exits with one line on stderr and status 2.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import TransformedEnv

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.configs import RECIPE_SECTIONS, EvaluateConfig, field_names, register_configs, unknown_override
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval import (
    box_env_kwargs,
    box_table,
    evaluate_locomotion,
    evaluate_parkour,
    locomotion_table,
    parkour_env_kwargs,
    parkour_table,
    plot_box,
    plot_parkour,
    run_box_benchmark,
    training_env_kwargs,
    zero_action_policy,
)
from parkour_torchrl.eval.terrain_eval import obstacle_table, type_table
from parkour_torchrl.eval.video import ChaseVideo
from parkour_torchrl.modules.student import StudentModel, constant_depth_policy, student_env_transforms
from parkour_torchrl.modules.teacher import TeacherModel, flat_scandots_policy, teacher_env_transforms
from parkour_torchrl.utils.hydra_app import register_recipe_help, sweep_job
from parkour_torchrl.utils import exit_on_config_error, load_checkpoint, resolve_device
from parkour_torchrl.utils.signals import interrupted_exit_status, stop_on_signals

#: Command-line flags accepted besides Hydra's ``key=value``: each sets the option to true.
FLAGS: dict[str, str] = {"--video": "video", "--disable_noise": "disable_noise", "--disable-noise": "disable_noise"}
#: Every option of ``conf/evaluate.yaml``: :class:`~parkour_torchrl.configs.EvaluateConfig`'s fields.
OPTIONS: tuple[str, ...] = tuple(field_names(EvaluateConfig))


def check_options(cfg: DictConfig) -> EvaluateConfig:
    """Every option known and valid (:class:`~parkour_torchrl.configs.EvaluateConfig`); ``video`` needs the box suite."""
    unknown = sorted(set(cfg.keys()) - set(OPTIONS) - {"hydra"})
    if unknown:
        raise ConfigError(f"unknown option {unknown[0]!r}; the options are {', '.join(OPTIONS)}")
    values = OmegaConf.to_container(cfg, resolve=True)
    values.pop("hydra", None)
    return EvaluateConfig.from_config(values)


def _policies(cfg: DictConfig, device: torch.device
              ) -> tuple[dict[str, Any], TeacherModel, StudentModel | None, list[tuple[str, Callable]]]:
    checkpoint = load_checkpoint(cfg.checkpoint)
    student = None
    if (checkpoint.get("model_config") or {}).get("kind") == "student":
        extra = checkpoint.get("extra") or {}
        if "teacher_config" not in extra or "teacher_model" not in extra:
            raise ConfigError(f"checkpoint={cfg.checkpoint} is a student checkpoint without its teacher (a weights-only "
                              "copy of an older scripts/weights_only.py?); copy the training checkpoint again")
        student = StudentModel.from_checkpoint(cfg.checkpoint, map_location=device)
        model = TeacherModel.from_config(checkpoint["extra"]["teacher_config"])
        model.load_state_dict(checkpoint["extra"]["teacher_model"])
        model = model.to(device)
        # the student's heading as trained: its yaw estimate where |delta_yaw| < the threshold
        policies = [("student", student.policy), ("teacher", model.policy),
                    ("student, constant depth", constant_depth_policy(student.policy)),
                    ("zero actions", zero_action_policy())]
    else:
        model = TeacherModel.from_checkpoint(cfg.checkpoint, map_location=device)
        policies = [("policy", model.policy), ("zero actions", zero_action_policy())]
    if not cfg.baselines:
        policies = [(label, policy) for label, policy in policies if label not in ("teacher", "zero actions")]
    return checkpoint, model, student, policies


def evaluate(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Runs ``cfg.suite`` on ``cfg.checkpoint``'s policies and zero actions; returns what ``evaluation.json`` holds."""
    check_options(cfg)  # before anything is loaded or built
    device = resolve_device(cfg.device)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    checkpoint, model, student, policies = _policies(cfg, device)
    env_kwargs = training_env_kwargs(checkpoint, path=cfg.checkpoint)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)

    def env_factory(kwargs: dict[str, Any], *, noise: bool) -> Callable[[], TransformedEnv]:
        def make_env() -> TransformedEnv:
            if student is not None:  # the robot's depth: the deploy pipeline (no artifacts, fixed blur)
                transforms = student_env_transforms(student, noise=noise, depth_mode="deploy", depth_seed=cfg.seed)
            else:
                transforms = teacher_env_transforms(noise=noise)
            return TransformedEnv(ParkourEnv(device=device, seed=cfg.seed, **kwargs), transforms)

        return make_env

    iteration = "?" if checkpoint.get("iteration") is None else checkpoint["iteration"] + 1
    kind = "student of a " if student is not None else ""
    print(f"{kind}{model.name} after {iteration} iterations, seed {cfg.seed}, deterministic actions\n")
    report: dict[str, Any] = {"checkpoint": str(Path(cfg.checkpoint).resolve()), "iteration": checkpoint.get("iteration"),
                              "model": model.name, "kind": "student" if student is not None else "teacher",
                              "seed": cfg.seed, "suite": list(cfg.suite), "completed": []}
    out = run_dir / "evaluation.json"
    try:  # written now (before any work: a folder that cannot take it is refused) and after every suite
        out.write_text(json.dumps(report, indent=2))
    except OSError as error:
        raise ConfigError(f"cannot write {out} ({error.strerror or error}); pick a writable hydra.run.dir=<dir>") from None
    suite = None
    try:
        for suite in cfg.suite:
            if suite == "locomotion":
                report["locomotion"] = _locomotion(cfg, env_kwargs, env_factory, policies, report, run_dir)
            elif suite == "parkour":
                report["parkour"] = _parkour(cfg, env_kwargs, env_factory, policies, run_dir, teacher=student is None)
            else:
                report["box"] = _box(cfg, env_kwargs, env_factory, policies, run_dir)
            report["completed"].append(suite)
            out.write_text(json.dumps(report, indent=2))
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: what is done stays
        report["interrupted"] = suite
        out.write_text(json.dumps(report, indent=2))
        done = ", ".join(report["completed"]) or "no suite"
        print(f"interrupted during {suite}: {out} holds {done}")
        return report
    print(f"wrote {out}")
    return report


def _locomotion(cfg, env_kwargs, env_factory, policies, report, run_dir: Path) -> dict[str, Any]:
    kwargs = dict(env_kwargs)
    if cfg.num_envs is not None:
        kwargs["num_envs"] = cfg.num_envs
    # The episode must not time out before `seconds` (small.yaml trains on 10 s episodes),
    # nor start part-way through (evaluate_locomotion sees to that too; the JSON says so).
    kwargs["episode_length_s"] = max(float(kwargs.get("episode_length_s", cfg.seconds)), float(cfg.seconds))
    if "random_initial_episode_length" in kwargs:
        kwargs["random_initial_episode_length"] = False
    make_env = env_factory(kwargs, noise=cfg.noise)
    results = {label: evaluate_locomotion(make_env, policy, seconds=cfg.seconds, seed=cfg.seed, levels=cfg.levels,
                                          noise=cfg.noise, progress=True, desc=f"locomotion: {label}")
               for label, policy in policies}
    section = {"env": kwargs, "results": results}
    # the locomotion evaluation alone, in the form it always had (scripts/gpu_check_summary.py reads it)
    (run_dir / "locomotion.json").write_text(json.dumps(
        {key: report[key] for key in ("checkpoint", "iteration", "model", "kind")} | section, indent=2))
    print(f"## locomotion: {kwargs['num_envs']} envs, {cfg.seconds:g} s, levels {cfg.levels}, "
          f"noise {'on' if cfg.noise else 'off'}\n")
    print(locomotion_table(results) + "\n")
    return section


def _parkour(cfg, env_kwargs, env_factory, policies, run_dir: Path, *, teacher: bool) -> dict[str, Any]:
    kwargs = parkour_env_kwargs(env_kwargs, per_tile=cfg.per_tile, seconds=cfg.seconds)
    make_env = env_factory(kwargs, noise=cfg.noise)
    if teacher:  # does it use its scandots? (the same teacher shown flat ground)
        policies = [policies[0], ("policy, flat scandots", flat_scandots_policy(policies[0][1])), *policies[1:]]
    results = {label: evaluate_parkour(make_env, policy, seconds=cfg.seconds, seed=cfg.seed, noise=cfg.noise,
                                       progress=True, desc=f"parkour: {label}")
               for label, policy in policies}
    plot = plot_parkour(results, run_dir / "parkour.png")
    print(f"## parkour: every tile of the training grid, {cfg.per_tile} envs each ({kwargs['num_envs']}), "
          f"{cfg.seconds:g} s, noise {'on' if cfg.noise else 'off'}\n")
    print(parkour_table(results) + "\n")
    if all("obstacles" in result for result in results.values()):
        print(f"### obstacle tiles ({', '.join(next(iter(results.values()))['obstacles']['types'])})\n")
        print(obstacle_table(results) + "\n")
    print("### each terrain type over its rows\n")
    print(type_table(results) + "\n")
    print(f"wrote {plot}\n")
    return {"env": kwargs, "results": results}


def _box(cfg, env_kwargs, env_factory, policies, run_dir: Path) -> dict[str, Any]:
    kwargs = box_env_kwargs(env_kwargs, height=cfg.box_height, trials=cfg.trials, time_limit=cfg.box_time_limit)
    noise = not cfg.disable_noise
    make_env = env_factory(kwargs, noise=noise)
    results, video = {}, None
    for index, (label, policy) in enumerate(policies):
        observer = None
        if cfg.video and index == 0:
            width, height = cfg.video_size
            video = ChaseVideo(run_dir / "box_trial.mp4", env_index=cfg.video_trial, width=int(width),
                               height=int(height))
            observer = video
        try:
            results[label] = run_box_benchmark(make_env, policy, time_limit=cfg.box_time_limit, seed=cfg.seed,
                                               noise=noise, progress=True, desc=f"box: {label}", observer=observer)
        finally:
            if observer is not None:
                video.close()
    plot = plot_box(results, run_dir / "box.png")
    print(f"## box: {cfg.box_height:g} m box, {cfg.trials} trials, {cfg.box_time_limit:g} s each, "
          f"deployment noise {'on' if noise else 'off'}\n")
    print(box_table(results) + "\n")
    print(f"wrote {plot}" + (f" and {video.path} ({video.frames} frames)" if video is not None else "") + "\n")
    # the env's terrain object itself is not JSON: its height and extent are in each result
    return {"env": {k: v for k, v in kwargs.items() if k != "terrain"}, "results": results}


def _flags_as_overrides(argv: list[str]) -> list[str]:
    """``--video`` (and the other :data:`FLAGS`) as Hydra's ``video=true``; anything else is left to Hydra."""
    return [f"{FLAGS[a]}=true" if a in FLAGS else a for a in argv]


def _check_override_keys(argv: list[str]) -> None:
    """An override of a key ``conf/evaluate.yaml`` lacks gets one line here, not Hydra's multi-line error."""
    for arg in argv:
        if arg.startswith("--") and arg not in FLAGS and \
                not arg.startswith(("--config", "--multirun", "--help", "--cfg", "--info", "--package", "--resolve",
                                    "--hydra-help", "--version", "--run")):
            raise ConfigError(f"unknown flag {arg!r}; the flags are {', '.join(FLAGS)} (or any option=value)")
    key = unknown_override(argv, EvaluateConfig)
    if key is not None:
        raise ConfigError(f"unknown option {key!r}; the options are {', '.join(OPTIONS)}")


register_configs()  # base_evaluate, EvaluateConfig's defaults, which conf/evaluate.yaml builds on
register_recipe_help(__doc__, RECIPE_SECTIONS["evaluate"])  # its --help (conf/hydra/help/recipe.yaml)


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
@sweep_job  # under -m, bad input fails its own job and the sweep goes on
def main(cfg: DictConfig) -> None:
    try:
        with stop_on_signals(), exit_on_config_error("evaluate"):  # SIGTERM stops it as Ctrl-C does
            report = evaluate(cfg, HydraConfig.get().runtime.output_dir)
    except KeyboardInterrupt:  # before the first suite began
        print("interrupted before any evaluation ran; nothing written")
        raise SystemExit(interrupted_exit_status()) from None
    if "interrupted" in report:
        raise SystemExit(interrupted_exit_status())


if __name__ == "__main__":
    sys.argv[1:] = _flags_as_overrides(sys.argv[1:])
    with exit_on_config_error("evaluate"):
        _check_override_keys(sys.argv[1:])
    main()
