"""What the phase-1 teacher sees: its observation keys, the env transforms that make them, an example.

The actor reads the 591-dim input of the paper (Sec. "Observation and Two-Phase Training"), assembled from
TensorDict entries in the order of :data:`parkour_torchrl.layout.ACTOR_INPUT_LAYOUT`::

    actor_proprio (48, noisy) | heading (2) | perception_latent (32, ScandotsEncoder)
    | phys_latent (20, PhysicsEncoder) | priv_robot (9) | proprio_history (480, noisy)

The noisy proprio vector and its history are produced by env transforms
(:func:`teacher_env_transforms`): the observation-noise and contact-flip
transforms first, then torchrl's :class:`~torchrl.envs.CatTensors` and
:class:`~torchrl.envs.CatFrames`, so the history is noisy as it is on the robot.
The critic reads noise-free observations only (:data:`CRITIC_OBS_LAYOUT`). The networks
that read these keys are :mod:`parkour_torchrl.modules.teacher`, which re-exports every
name here.
"""

from __future__ import annotations

import functools

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs import CatFrames, CatTensors, Compose, ExcludeTransform, RewardSum, StepCounter, Transform, UnaryTransform

from parkour_torchrl import layout
from parkour_torchrl.errors import ConfigError

__all__ = [
    "ACTOR_INPUT_KEY",
    "ACTOR_PROPRIO_KEY",
    "CRITIC_INPUT_DIM",
    "CRITIC_INPUT_KEY",
    "CRITIC_OBS_LAYOUT",
    "HISTORY_LATENT_KEY",
    "PERCEPTION_LATENT_KEY",
    "PHASE1_ACTOR_INPUT_KEYS",
    "PHYS_LATENT_KEY",
    "PROPRIO_FRAMES_KEY",
    "PROPRIO_HISTORY_KEY",
    "SCANDOT_UNDER_BASE",
    "TRAINED_INPUT_COLUMNS",
    "VELOCITY_ESTIMATE_KEY",
    "Concat",
    "example_teacher_observation",
    "flat_scandots_policy",
    "teacher_env_transforms",
]

# Keys written by the teacher's transforms and modules (the env's own keys are in
# parkour_torchrl.layout).
ACTOR_PROPRIO_KEY: NestedKey = ("actor", "proprio")  # noisy 48-vector
PROPRIO_HISTORY_KEY: NestedKey = ("actor", "proprio_history")  # noisy o_{t-10} ... o_{t-1}, 10 x 48
PROPRIO_FRAMES_KEY: NestedKey = ("actor", "proprio_frames")  # o_{t-10} ... o_t, dropped once the history is cut
PERCEPTION_LATENT_KEY: NestedKey = "perception_latent"
PHYS_LATENT_KEY: NestedKey = "phys_latent"
HISTORY_LATENT_KEY: NestedKey = "history_latent"
VELOCITY_ESTIMATE_KEY: NestedKey = "velocity_estimate"
ACTOR_INPUT_KEY: NestedKey = "actor_input"
# The actor-input columns that come from encoders trained through the actor (the
# scandots and physics latents, adjacent in the layout); every other column is an
# observation, so the actor's first layer computes the input gradient of these only.
TRAINED_INPUT_COLUMNS: slice = slice(layout.actor_input_slice("perception_latent").start,
                                     layout.actor_input_slice("phys_latent").stop)
CRITIC_INPUT_KEY: NestedKey = ("critic", "input")

# Actor-input components in layout order, mapped to the TensorDict key that holds
# each of them in phase 1 (the robot latent is the true, scaled base velocity).
PHASE1_ACTOR_INPUT_KEYS: dict[str, NestedKey] = {
    "proprio": ACTOR_PROPRIO_KEY,
    "heading": layout.HEADING_KEY,
    "perception_latent": PERCEPTION_LATENT_KEY,
    "phys_latent": PHYS_LATENT_KEY,
    "robot_latent": layout.PRIV_ROBOT_KEY,
    "proprio_history": PROPRIO_HISTORY_KEY,
}
assert tuple(PHASE1_ACTOR_INPUT_KEYS) == tuple(name for name, _ in layout.ACTOR_INPUT_LAYOUT)

# Noise-free critic observation, with widths (sum 220).
CRITIC_OBS_LAYOUT: tuple[tuple[NestedKey, int], ...] = (
    (layout.CRITIC_PROPRIO_KEY, layout.PROPRIO_DIM),
    (layout.HEADING_KEY, layout.HEADING_DIM),
    (layout.SCANDOTS_KEY, layout.SCANDOTS_DIM),
    (layout.PRIV_PHYS_KEY, layout.PRIV_PHYS_DIM),
    (layout.PRIV_ROBOT_KEY, layout.PRIV_ROBOT_DIM),
)
CRITIC_INPUT_DIM: int = sum(w for _, w in CRITIC_OBS_LAYOUT)


class Concat(nn.Module):
    """Concatenates its tensor arguments along the last dimension.

    tensordict has no module that concatenates entries (torchrl's ``CatTensors``
    is an env transform, not a ``TensorDictModule``), hence this one-liner, used
    inside :class:`~tensordict.nn.TensorDictModule` to build network inputs.

    Examples:
        >>> import torch
        >>> Concat()(torch.zeros(2, 3), torch.ones(2, 1)).shape
        torch.Size([2, 4])
    """

    def forward(self, *tensors: torch.Tensor) -> torch.Tensor:
        return torch.cat(tensors, dim=-1)


def teacher_env_transforms(
    *,
    noise: bool = True,
    history_len: int = layout.HISTORY_LEN,
    episode_stats: bool = True,
) -> Compose:
    """The env transforms that produce the teacher's noisy proprio and its history.

    In order: the paper's observation noise on the ``("proprio", c)`` components and
    the foot-contact flips (both skipped with ``noise=False``), the concatenation of
    the components into :data:`ACTOR_PROPRIO_KEY` (layout order, components kept
    for the critic-side consumers), the history at :data:`PROPRIO_HISTORY_KEY`: the
    ``history_len`` noisy vectors *before* the current one, oldest first
    (o_{t-10} ... o_{t-1}, paper Sec. III; EP's ``compute_observations`` builds the
    actor input before appending the current frame), padded with the episode's first
    observation, and, with ``episode_stats``, torchrl's :class:`~torchrl.envs.RewardSum`
    and :class:`~torchrl.envs.StepCounter` for the episode return and length.

    The history is TorchRL's :class:`~torchrl.envs.CatFrames` over ``history_len + 1``
    frames with the newest dropped (a :class:`~torchrl.envs.UnaryTransform`), the
    frames entry then excluded. Two details differ from EP, both at the start of an
    episode: EP's first observation sees a zeroed history (``reset_idx`` zeroes the
    buffer, which its own comment marks as unwanted) and its second sees ten copies of
    the first, as here; from the third on EP pads with the second observation instead
    of the first. EP also zeroes the heading entries (``delta_yaw``) inside its history
    (``obs_buf[:, 6:8] = 0``): here the heading is its own key, not part of the 48
    proprio entries, so the history holds no heading at all.

    Args:
        noise: apply the paper's noise and contact-flip transforms.
        history_len: number of proprio vectors in the history.
        episode_stats: append ``RewardSum`` and ``StepCounter``.

    Returns:
        A :class:`~torchrl.envs.Compose` to wrap a ``ParkourEnv`` with.

    Examples:
        >>> t = teacher_env_transforms(noise=False)
        >>> [type(x).__name__ for x in t]
        ['CatTensors', 'CatFrames', 'UnaryTransform', 'ExcludeTransform', 'RewardSum', 'StepCounter']
    """
    if history_len < 1:
        raise ConfigError(f"history_len must be >= 1, got {history_len}")
    transforms: list[Transform] = []
    if noise:
        transforms.extend(_noise_transforms())
    transforms.append(
        CatTensors(
            in_keys=[(layout.PROPRIO_KEY, c) for c in layout.PROPRIO_KEYS],
            out_key=ACTOR_PROPRIO_KEY,
            del_keys=False,
            sort=False,  # keep the layout order, not alphabetical
        )
    )
    transforms.extend([
        CatFrames(N=history_len + 1, dim=-1, in_keys=[ACTOR_PROPRIO_KEY], out_keys=[PROPRIO_FRAMES_KEY]),
        UnaryTransform(in_keys=[PROPRIO_FRAMES_KEY], out_keys=[PROPRIO_HISTORY_KEY],
                       fn=functools.partial(_drop_newest_frame, width=layout.PROPRIO_DIM)),
        ExcludeTransform(PROPRIO_FRAMES_KEY),
    ])
    if episode_stats:
        transforms.extend([RewardSum(), StepCounter()])
    return Compose(*transforms)


def _drop_newest_frame(frames: torch.Tensor, width: int) -> torch.Tensor:
    # Module level (not a lambda) so that the transform pickles into ParallelEnv workers.
    return frames[..., :-width]


def _noise_transforms() -> list[Transform]:
    from parkour_torchrl.transforms import FootContactFlip, ObservationNoise

    return [ObservationNoise.paper(), FootContactFlip()]


def example_teacher_observation(batch_size: int = 1, device: str | torch.device = "cpu"):
    """A random TensorDict with every key the teacher's networks read (for docs and tests).

    Examples:
        >>> example_teacher_observation(2)["actor", "proprio_history"].shape
        torch.Size([2, 480])
    """
    from tensordict import TensorDict

    b = (batch_size,)
    td = TensorDict(
        {
            layout.HEADING_KEY: torch.randn(*b, layout.HEADING_DIM),
            layout.SCANDOTS_KEY: torch.randn(*b, layout.SCANDOTS_DIM),
            layout.PRIV_PHYS_KEY: torch.randn(*b, layout.PRIV_PHYS_DIM),
            layout.PRIV_ROBOT_KEY: torch.randn(*b, layout.PRIV_ROBOT_DIM),
        },
        batch_size=b,
        device=device,
    )
    td[layout.CRITIC_PROPRIO_KEY] = torch.randn(*b, layout.PROPRIO_DIM, device=device)
    td[ACTOR_PROPRIO_KEY] = torch.randn(*b, layout.PROPRIO_DIM, device=device)
    td[PROPRIO_HISTORY_KEY] = torch.randn(*b, layout.HISTORY_LEN * layout.PROPRIO_DIM, device=device)
    return td


#: Index of the scandot right under the base (x = 0, y = 0 of EP's grid), x-major as the env packs them.
SCANDOT_UNDER_BASE: int = layout.SCANDOTS_X.index(0.0) * len(layout.SCANDOTS_Y) + layout.SCANDOTS_Y.index(0.0)


class _FlatGround(nn.Module):
    def forward(self, scandots: torch.Tensor) -> torch.Tensor:
        return scandots[..., SCANDOT_UNDER_BASE:SCANDOT_UNDER_BASE + 1].expand_as(scandots).clone()


def flat_scandots_policy(policy: TensorDictModuleBase,
                         scandots_key: NestedKey = layout.SCANDOTS_KEY) -> TensorDictSequential:
    """``policy`` shown flat ground under and ahead of it: does the teacher use its scandots?

    Every scandot takes the value of the dot under the base, ``clip(base_z - 0.3 - h, -1, 1)``
    with ``h`` the ground right below the robot: the base height it reads stays as it is,
    the terrain around it (a box face ahead, a gap, a hurdle) disappears. A teacher that
    walks its obstacle tiles by perception reaches fewer goals and falls more with it.

    Examples:
        >>> import torch
        >>> td = example_teacher_observation(2)
        >>> td["scandots"] = torch.rand(2, 132)
        >>> from parkour_torchrl.modules.teacher import TeacherModel
        >>> out = flat_scandots_policy(TeacherModel("mlp_small").policy)(td)
        >>> bool((out["scandots"] == out["scandots"][:, :1]).all()), "action" in out.keys()
        (True, True)
    """
    return TensorDictSequential(TensorDictModule(_FlatGround(), in_keys=[scandots_key], out_keys=[scandots_key]),
                                policy)
