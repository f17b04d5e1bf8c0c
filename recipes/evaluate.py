"""Deterministic locomotion evaluation of a teacher or student checkpoint, against a standing robot.

    python recipes/evaluate.py checkpoint=outputs/ppo_teacher/moe/<time>/checkpoints/last.pt
    python recipes/evaluate.py checkpoint=<path> num_envs=256 seconds=20 seed=1 levels=spread
    python recipes/evaluate.py checkpoint=outputs/student/<time>/checkpoints/last.pt

A student checkpoint (``recipes/student.py``) is evaluated on its camera env (deploy-mode
depth pipeline) together with the teacher it stores, the same student with a constant
depth image (does it use its camera?) and zero actions, all on identical fresh envs.

Builds the checkpoint's training env (its saved ``config.env``; ``num_envs``, ``seed``
and ``levels`` overridable), runs the checkpoint's policy with its mean action and then
zero actions on identical fresh envs (same seed: same physics, commands and pushes) for
one episode of ``seconds`` each (:func:`parkour_torchrl.eval.evaluate_locomotion`), prints
a Markdown table (forward distance, fall fraction, time survived, goals reached; overall
and per terrain type) and writes ``locomotion.json`` to the run directory. Bad input (a
missing or unreadable checkpoint, a value out of range) exits with one line on stderr
and status 2.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from torchrl.envs import TransformedEnv

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.eval import LEVELS, evaluate_locomotion, locomotion_table, training_env_kwargs, zero_action_policy
from parkour_torchrl.modules.student import StudentModel, constant_depth_policy, student_env_transforms
from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms
from parkour_torchrl.utils import exit_on_config_error, load_checkpoint, resolve_device, validate_config
from parkour_torchrl.utils.config import boolean, non_negative_int, one_of, optional, positive_int, positive_number


def _checkpoint_path(value: Any) -> str | None:
    return None if isinstance(value, str) and value else "a checkpoint path (outputs/ppo_teacher/<model>/<time>/checkpoints/last.pt)"


SCHEMA = {"checkpoint": _checkpoint_path, "seconds": positive_number, "seed": non_negative_int,
          "num_envs": optional(positive_int), "levels": one_of(*LEVELS), "noise": boolean,
          "torch_threads": optional(positive_int)}


def evaluate(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """Evaluates ``cfg.checkpoint``'s policy and zero actions; returns what ``locomotion.json`` holds."""
    validate_config(cfg, SCHEMA)  # before anything is loaded or built
    device = resolve_device(cfg.device)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    checkpoint = load_checkpoint(cfg.checkpoint)
    env_kwargs = training_env_kwargs(checkpoint, path=cfg.checkpoint)
    student = None
    if (checkpoint.get("model_config") or {}).get("kind") == "student":
        student = StudentModel.from_checkpoint(cfg.checkpoint, map_location=device)
        model = TeacherModel.from_config(checkpoint["extra"]["teacher_config"])
        model.load_state_dict(checkpoint["extra"]["teacher_model"])
        model = model.to(device)
    else:
        model = TeacherModel.from_checkpoint(cfg.checkpoint, map_location=device)
    if cfg.num_envs is not None:
        env_kwargs["num_envs"] = cfg.num_envs
    # The episode must not time out before `seconds` (small.yaml trains on 10 s episodes),
    # nor start part-way through (evaluate_locomotion sees to that too; the JSON says so).
    env_kwargs["episode_length_s"] = max(float(env_kwargs.get("episode_length_s", cfg.seconds)), float(cfg.seconds))
    if "random_initial_episode_length" in env_kwargs:
        env_kwargs["random_initial_episode_length"] = False

    def make_env() -> TransformedEnv:
        if student is not None:  # the robot's depth: the deploy pipeline (no artifacts, fixed blur)
            transforms = student_env_transforms(student, noise=cfg.noise, depth_mode="deploy", depth_seed=cfg.seed)
        else:
            transforms = teacher_env_transforms(noise=cfg.noise)
        return TransformedEnv(ParkourEnv(device=device, seed=cfg.seed, **env_kwargs), transforms)

    policies = [("policy", model.policy), ("zero actions", zero_action_policy())]
    if student is not None:
        # the student's heading as trained: its yaw estimate where |delta_yaw| < the threshold
        policies = [("student", student.policy), ("teacher", model.policy),
                    ("student, constant depth", constant_depth_policy(student.policy)),
                    ("zero actions", zero_action_policy())]
    results = {
        label: evaluate_locomotion(make_env, policy, seconds=cfg.seconds, seed=cfg.seed, levels=cfg.levels,
                                   noise=cfg.noise, progress=True, desc=label)
        for label, policy in policies
    }
    report = {"checkpoint": str(Path(cfg.checkpoint).resolve()), "iteration": checkpoint.get("iteration"),
              "model": model.name, "kind": "student" if student is not None else "teacher", "env": env_kwargs,
              "results": results}
    out = Path(run_dir) / "locomotion.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    iteration = "?" if checkpoint.get("iteration") is None else checkpoint["iteration"] + 1
    kind = "student of a " if student is not None else ""
    print(f"{kind}{model.name} after {iteration} iterations, {env_kwargs['num_envs']} envs, {cfg.seconds:g} s, "
          f"seed {cfg.seed}, levels {cfg.levels}, deterministic actions\n")
    print(locomotion_table(results))
    print(f"\nwrote {out}")
    return report


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    with exit_on_config_error("evaluate"):
        evaluate(cfg, HydraConfig.get().runtime.output_dir)


if __name__ == "__main__":
    main()
