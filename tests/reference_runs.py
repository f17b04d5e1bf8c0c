"""Seeded runs whose figures are recorded in ``tests/data/reference_runs.pt``.

Refactors that must not change behaviour (issue "open for extension") are checked against
these records: a seeded ParkourEnv rollout under random actions and the teacher recipe's
smoke run. Regenerate only for an intended behaviour change, and say why in the commit:

    MUJOCO_GL=egl .venv/bin/python -m tests.reference_runs
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import torch

REFERENCE = Path(__file__).parent / "data" / "reference_runs.pt"


def _checksums(td) -> dict[str, torch.Tensor]:
    """Float64 sum and sum of squares of every floating leaf of ``td``, keyed by its dotted name."""
    out = {}
    for key, value in td.items(include_nested=True, leaves_only=True):
        name = key if isinstance(key, str) else ".".join(key)
        value = value.detach().to(torch.float64)
        out[name] = torch.stack([value.sum(), value.square().sum()])
    return out


def env_rollout(steps: int = 40) -> dict[str, torch.Tensor]:
    """16 envs on a 2 x 6 grid of every type, seed 0, uniform random actions in [-2, 2]: per-step checksums."""
    from parkour_torchrl.envs import ParkourEnv

    env = ParkourEnv(num_envs=16, terrain={"num_rows": 2, "num_cols": 6, "seed": 0}, num_threads=1,
                     random_initial_episode_length=True, action_delay=True,
                     randomization={"push_interval_s": 0.3, "push_vel_xy": 0.5}, seed=0)
    generator = torch.Generator().manual_seed(0)
    td = env.reset()
    records: dict[str, list[torch.Tensor]] = {}
    for name, value in _checksums(td).items():
        records.setdefault(f"reset.{name}", []).append(value)
    for _ in range(steps):
        action = torch.rand(16, 12, generator=generator, dtype=torch.float32) * 4 - 2
        td["action"] = action.to(env.action_spec.dtype)
        stepped, td = env.step_and_maybe_reset(td)  # resets ended episodes, as a collector does
        for name, value in _checksums(stepped["next"]).items():
            records.setdefault(name, []).append(value)
        for name, value in _checksums(td).items():
            records.setdefault(f"after_reset.{name}", []).append(value)
    return {name: torch.stack(values) for name, values in records.items()}


def teacher_smoke_run() -> dict[str, torch.Tensor]:
    """The recipe tests' tiny mlp_small teacher (2 iterations, 4 envs): its parameters' checksums after training."""
    from tests.recipes.recipe_helpers import train_tiny_teacher

    from parkour_torchrl.utils import load_checkpoint

    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = load_checkpoint(train_tiny_teacher(Path(tmp)))
    out = {}
    for name, value in checkpoint["model"].items():
        if torch.is_tensor(value) and value.is_floating_point():
            value = value.to(torch.float64)
            out[name] = torch.stack([value.sum(), value.square().sum()])
    return out


def record() -> None:
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"env_rollout": env_rollout(), "teacher_smoke_run": teacher_smoke_run()}, REFERENCE)
    print(f"wrote {REFERENCE}")


if __name__ == "__main__":
    record()
