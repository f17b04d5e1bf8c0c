"""Recording a policy's rollout for the expert analysis: gates, inputs, raw contacts and positions per step (:func:`record_rollout`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs import EnvBase

from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.experts import GateRecorder
from parkour_torchrl.eval.rollout import EvalStep, diagnostics_on, evaluation_mode, parkour_base_env, rollout

__all__ = [
    "record_rollout",
]


def record_rollout(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    module: nn.Module,
    steps: int,
    *,
    layer: str | None = None,
    seed: int | None = 0,
    noise: bool = False,
    keep_inputs: bool = True,
    progress: bool = False,
    desc: str = "rollout",
) -> dict[str, Any]:
    """Runs ``policy`` deterministically for ``steps`` and records the MoE's gates with the robot's state.

    ``module`` is the part of ``policy`` holding the MoE (for the teacher,
    ``model.actor.net``, whose input is the 591-wide actor input); it is hooked by a
    :class:`GateRecorder`. The env is run by :func:`~parkour_torchrl.eval.rollout.rollout`
    as :func:`~parkour_torchrl.eval.evaluate_locomotion` runs it (:func:`~parkour_torchrl.eval.rollout.evaluation_mode`:
    curriculum frozen, noise off unless ``noise``, modules in eval mode, the policy's
    deterministic action), one episode per env from a seeded reset (``seed`` None: no
    reseeding) and no reset after an env's first end (``valid`` marks the steps before
    it), for all ``steps``. The positions and contacts are the env's ``"diagnostics"``;
    foot contacts are the simulator's raw contacts of each step (contact-sensor force
    above ``go2.FOOT_CONTACT_THRESHOLD_N``; not the filtered, possibly flipped observation).

    Args:
        env: a ParkourEnv or a ``TransformedEnv`` around one, with the policy's transforms.
        policy: reads the env's tensordict, writes ``"action"``; runs ``module`` once a step.
        module: the MoE-holding module to hook.
        steps: policy steps.
        layer: which MoE layer, when ``module`` holds several.
        seed: seeds the env before the evaluated reset.
        noise: keep the env's stochastic transforms on.
        keep_inputs: also keep the MoE's input and ``module``'s input.
        progress: a tqdm bar over the steps.
        desc: the bar's label.

    Returns:
        Tensors with leading dims ``(steps, envs)``: ``gates`` (n), ``moe_inputs`` and
        ``inputs`` (with ``keep_inputs``), ``contacts`` (4, bool; leg order
        ``go2.LEGS``), ``base_pos`` (3, world), ``foot_pos`` (4, 3: the foot spheres'
        centres, world), ``goal_index``, ``valid`` (bool), all after each step; ``fell``
        ``(envs,)`` (the first episode ended by a termination); ``terrain_type``,
        ``terrain_row`` (lists over envs), ``dt``, ``steps``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms
        >>> model = TeacherModel("moe")
        >>> env = TransformedEnv(ParkourEnv(num_envs=2, terrain={"num_rows": 1, "num_cols": 2}, num_threads=1, seed=0),
        ...                      teacher_env_transforms(noise=False))
        >>> rec = record_rollout(env, model.policy, model.actor.net, steps=3)
        >>> rec["gates"].shape, rec["inputs"].shape, rec["contacts"].shape, rec["terrain_type"]
        (torch.Size([3, 2, 16]), torch.Size([3, 2, 591]), torch.Size([3, 2, 4]), ['box', 'hurdle'])
    """
    from parkour_torchrl.transforms import set_noise_seed

    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"steps must be an integer >= 1, got {steps!r}")
    base = parkour_base_env(env)
    n_env = base.num_envs
    contacts, positions, feet, goal_index, valid = [], [], [], [], []
    fell = torch.zeros(n_env, dtype=torch.bool)
    recorder = GateRecorder(module, layer, keep_inputs=keep_inputs)

    def record(step: EvalStep) -> None:
        calls = len(recorder.gates) - (step.step - 1)
        if calls != 1:
            raise ConfigError(f"the policy ran the hooked MoE {calls} times in a step; "
                              "record_rollout needs exactly one call per step")
        d = step.diagnostics
        active = step.active.reshape(n_env).cpu()
        valid.append(active)
        contacts.append(d["foot_contact"].cpu())
        positions.append(d["base_pos"].detach().cpu())
        feet.append(d["foot_pos"].detach().cpu())
        goal_index.append(d["goal_index"][:, 0].cpu())
        done = step.td.get(("next", "done")).reshape(n_env).cpu()
        fell.logical_or_(active & done & step.td.get(("next", "terminated")).reshape(n_env).cpu())

    with evaluation_mode(env, policy, module, noise=noise), diagnostics_on(env), recorder:
        env.reset()  # takes a random initial episode step, if the env has one (as evaluate_locomotion)
        if seed is not None:
            env.set_seed(seed)
            if noise:
                set_noise_seed(env, seed)
        td = env.reset()
        rollout(env, policy, td, steps, observers=[record], stop_when_done=False, progress=progress, desc=desc)
    out: dict[str, Any] = {
        "gates": torch.stack([g.reshape(n_env, -1).cpu() for g in recorder.gates]),
        "contacts": torch.stack(contacts),
        "base_pos": torch.stack(positions).float(),
        "foot_pos": torch.stack(feet).float(),
        "goal_index": torch.stack(goal_index),
        "valid": torch.stack(valid),
        "fell": fell,
        "terrain_type": [base.terrain.col_types[c] for c in base.terrain_cols.tolist()],
        "terrain_row": base.terrain_levels.tolist(),
        "dt": float(base.dt),
        "steps": steps,
    }
    if keep_inputs:
        out["moe_inputs"] = torch.stack([h.reshape(n_env, -1).cpu() for h in recorder.moe_inputs])
        if recorder.inputs:
            out["inputs"] = torch.stack([x.reshape(n_env, -1).cpu() for x in recorder.inputs])
    return out
