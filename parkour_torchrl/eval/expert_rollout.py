"""Recording a policy's rollout for the expert analysis: gates, inputs, raw contacts and positions per step (:func:`record_rollout`)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from parkour_torchrl._attributes import eval_mode, set_attribute
from parkour_torchrl.errors import ConfigError
from parkour_torchrl.eval.experts import GateRecorder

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
    :class:`GateRecorder`. The env is used as :func:`~parkour_torchrl.eval.evaluate_locomotion`
    does: curriculum frozen, noise off unless ``noise``, modules in eval mode (no routing
    noise), the policy's deterministic action, one episode per env from a seeded reset
    (``seed`` None: no reseeding) and no reset after an env's first end (``valid`` marks
    the steps before it). Foot contacts are the simulator's raw contacts of each step
    (contact-sensor force above ``go2.FOOT_CONTACT_THRESHOLD_N``; not the filtered,
    possibly flipped observation).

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
    from tqdm import tqdm

    from parkour_torchrl.envs.observations import foot_contact
    from parkour_torchrl.envs.state import StateReader
    from parkour_torchrl.eval.locomotion import parkour_base_env
    from parkour_torchrl.transforms import disable_noise, set_noise_seed

    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"steps must be an integer >= 1, got {steps!r}")
    base = parkour_base_env(env)
    reader = StateReader(base.indices, base.sim.qpos.device)
    n_env = base.num_envs
    contacts, positions, feet, goal_index, valid = [], [], [], [], []
    recorder = GateRecorder(module, layer, keep_inputs=keep_inputs)
    with contextlib.ExitStack() as stack:
        stack.enter_context(set_attribute([base], "curriculum_enabled", False))
        stack.enter_context(contextlib.nullcontext() if noise else disable_noise(env))
        stack.enter_context(eval_mode(policy))
        stack.enter_context(eval_mode(module))
        stack.enter_context(torch.no_grad())
        stack.enter_context(set_exploration_type(ExplorationType.DETERMINISTIC))
        stack.enter_context(recorder)
        env.reset()  # takes a random initial episode step, if the env has one (as evaluate_locomotion)
        if seed is not None:
            env.set_seed(seed)
            if noise:
                set_noise_seed(env, seed)
        td = env.reset()
        ended = torch.zeros(n_env, dtype=torch.bool)
        fell = torch.zeros(n_env, dtype=torch.bool)
        no_contact = torch.zeros(n_env, 4, dtype=torch.bool, device=base.sim.qpos.device)
        for _ in tqdm(range(steps), desc=desc, disable=not progress, leave=False):
            calls = len(recorder.gates)
            td = policy(td)
            if len(recorder.gates) != calls + 1:
                raise ConfigError(f"the policy ran the hooked MoE {len(recorder.gates) - calls} times in a step; "
                                  "record_rollout needs exactly one call per step")
            valid.append(~ended)
            td = env.step(td)
            state = reader.read(base.sim)
            raw, _ = foot_contact(state.foot_force, no_contact)  # raw: this step's sensors alone
            contacts.append(raw.cpu())
            positions.append(state.base_pos.detach().cpu().clone())
            feet.append(state.foot_pos.detach().cpu().clone())
            goal_index.append(base.goal_index.detach().cpu().clone())
            done = td.get(("next", "done")).reshape(n_env).cpu()
            fell |= ~ended & done & td.get(("next", "terminated")).reshape(n_env).cpu()
            ended = ended | done
            td = step_mdp(td)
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
