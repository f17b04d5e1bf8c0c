"""How much of an untrained teacher's reward the clip at 0 removes, per initial action std.

Rolls the quick start's env (``conf/env/small.yaml``, the teacher's noise transforms) for
``--steps`` policy steps with an untrained MoE teacher of each ``--std`` and prints the
share of steps whose total (the sum of the scaled reward terms) is below 0, which EP's
``only_positive_rewards`` clips to 0, the mean reward, and the mean of each term.

    python scripts/reward_clip_probe.py --std 1.0 0.5 0.3
    python scripts/reward_clip_probe.py --ep --std 1.0 0.5 0.3    # EP's Table III weights, no termination penalty
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torchrl.envs import TransformedEnv

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from parkour_torchrl.envs import ParkourEnv  # noqa: E402
from parkour_torchrl.modules.teacher import make_teacher_model, teacher_env_transforms  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--std", type=float, nargs="+", default=[1.0, 0.5, 0.3])
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--num-envs", type=int, default=128)
    parser.add_argument("--override", nargs="*", default=[], help="env keys as key=value (OmegaConf dotlist)")
    parser.add_argument("--ep", action="store_true", help="EP's reward weights and no termination penalty")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    env_cfg = OmegaConf.merge(OmegaConf.load(ROOT / "conf" / "env" / "small.yaml"), OmegaConf.from_dotlist(args.override))
    env_kwargs = {k: v for k, v in OmegaConf.to_container(env_cfg).items() if k != "name"}
    env_kwargs["num_envs"] = args.num_envs
    if args.ep:
        env_kwargs.update(rewards={}, termination_penalty=0.0)
    model_cfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf" / "model" / "moe.yaml"))
    for std in args.std:
        torch.manual_seed(0)
        model = make_teacher_model(model_cfg, init_action_std=std)
        env = TransformedEnv(ParkourEnv(seed=0, **env_kwargs), teacher_env_transforms(noise=True))
        with torch.no_grad():
            td = env.rollout(args.steps, model.policy, break_when_any_done=False)
        terms = td["next", "reward_terms"]
        total = sum(terms[k] for k in terms.keys())
        means = " ".join(f"{k}={float(terms[k].mean()):.4f}" for k in terms.keys() if abs(float(terms[k].mean())) > 1e-4)
        print(f"std {std}: {float((total < 0).float().mean()):.0%} of steps clipped to 0, "
              f"mean reward {float(td['next', 'reward'].mean()):.5f}; {means}")
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
