"""The untrained reference for the teacher's learning curves: a Gaussian random policy.

Runs the env of the PPO teacher's config (same transforms, same curriculum) under
``action ~ N(0, algo.init_action_std^2)`` for ``algo.max_iterations`` collector batches
and prints, and writes to ``random_baseline.json`` in the run directory, the mean of the
metrics the training logs (episode return, reward per step, each reward term, terrain
level):

    python recipes/random_baseline.py algo.max_iterations=20          # small env
    python recipes/random_baseline.py env=paper algo.max_iterations=5
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from torchrl.envs import TransformedEnv

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.eval.baseline import random_policy_metrics
from parkour_torchrl.modules.teacher import teacher_env_transforms
from parkour_torchrl.configs import TEACHER_SECTIONS, register_configs
from parkour_torchrl.utils.hydra_app import register_recipe_help, sweep_job
from parkour_torchrl.utils import exit_on_config_error, register_resolvers

register_resolvers()  # the teacher's config names its run folder through them
register_configs()  # the dataclass defaults conf/'s YAML builds on (parkour_torchrl/configs.py)


register_recipe_help(__doc__, TEACHER_SECTIONS)  # its --help (conf/hydra/help/recipe.yaml)


@hydra.main(config_path="../conf", config_name="ppo_teacher", version_base="1.3")
@sweep_job  # under -m, bad input fails its own job and the sweep goes on
def main(cfg: DictConfig) -> None:
    with exit_on_config_error("random_baseline"):
        _run(cfg)


def _run(cfg: DictConfig) -> None:
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    env_kwargs = {k: v for k, v in cfg.env.items() if k != "name"}
    env = TransformedEnv(
        ParkourEnv(device=cfg.device, seed=cfg.seed, **env_kwargs), teacher_env_transforms(noise=cfg.noise)
    )
    metrics = random_policy_metrics(
        env, iterations=cfg.algo.max_iterations, steps_per_env=cfg.algo.steps_per_env,
        std=cfg.algo.init_action_std, seed=cfg.seed,
    )
    env.close()
    out = Path(HydraConfig.get().runtime.output_dir) / "random_baseline.json"
    out.write_text(json.dumps(metrics, indent=2, sort_keys=True))
    for key in sorted(metrics):
        print(f"{key:40s} {metrics[key]: .5f}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
