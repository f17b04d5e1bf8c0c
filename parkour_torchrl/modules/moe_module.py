"""The sparse MoE layer as a TensorDict module: configurable keys, its aux loss and noise as entries.

:class:`SparseMoEModule` wraps a :class:`~parkour_torchrl.modules.moe.SparseMoE`, writes its
output, gates, load-balancing loss and routing noise to a tensordict, and declares the
loss and the noise (``aux_loss_keys``, ``replay_keys``) for the PPO and DAgger losses
(:mod:`parkour_torchrl.modules.auxiliary`).
"""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from parkour_torchrl.modules.moe import SparseMoE

__all__ = ["SparseMoEModule"]


class SparseMoEModule(TensorDictModuleBase):
    """A :class:`SparseMoE` layer as a TensorDict module: configurable keys, composable aux losses.

    Reads ``in_keys`` (concatenated along the last dim, in order) and writes four entries:

    - ``out_keys[0]``: the mixture's output ``(*batch, out_features)``;
    - the gates ``(*batch, num_experts)`` (``out_keys[1]``, default ``(prefix, "gates")``);
    - the auxiliary (load-balancing) loss of this call (``out_keys[2]``, default
      ``(prefix, "aux_loss")``): one scalar over the whole batch, broadcast to the
      input's batch shape so that it fits the tensordict; ``.mean()`` recovers the
      scalar and its gradient;
    - the routing noise actually used (``out_keys[3]``, default ``(prefix, "noise")``):
      N(0, 1) draws in training mode, zeros in eval mode (``.eval()`` is what turns the
      noise off, not the exploration type: see :class:`SparseMoE`).

    The module declares its loss under the name ``f"{prefix}_aux"`` and its noise as a
    replay entry (``aux_loss_keys``, ``replay_keys``: the interface of
    :mod:`parkour_torchrl.modules.auxiliary`), so that several layers in one
    ``TensorDictSequential`` with different prefixes keep their losses apart
    (``loss_<prefix>_aux`` in :class:`~parkour_torchrl.objectives.MoEPPOLoss`) or sum
    them (:func:`~parkour_torchrl.modules.auxiliary.total_aux_loss`). Two layers with
    the same prefix would overwrite each other's entries: that is refused when the
    losses read the declarations.

    With ``replay_noise`` set (:func:`~parkour_torchrl.modules.auxiliary.replay_recorded_noise`,
    as the PPO losses do) the module reads its noise entry back instead of drawing, so a
    recomputation reproduces the gates of collection exactly.

    Args:
        moe: the layer (its widths, experts, top k and loss weights).
        in_keys: entries read and concatenated along the last dim.
        out_keys: the output key, optionally followed by the gates, aux-loss and noise keys.

    Keyword Args:
        prefix: the root of the default gate, aux-loss and noise keys and the loss name.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> seq = TensorDictSequential(
        ...     SparseMoEModule(SparseMoE(16, 16, 8, 2), in_keys=["h"], out_keys=["h1"], prefix="moe1"),
        ...     SparseMoEModule(SparseMoE(16, 4, 8, 2), in_keys=["h1"], out_keys=["y"], prefix="moe2"),
        ... )
        >>> td = seq(TensorDict(h=torch.randn(5, 3, 16), batch_size=[5, 3]))
        >>> td["y"].shape, td["moe1", "gates"].shape, td["moe2", "aux_loss"].shape
        (torch.Size([5, 3, 4]), torch.Size([5, 3, 8]), torch.Size([5, 3]))
        >>> from parkour_torchrl.modules.auxiliary import aux_loss_keys
        >>> aux_loss_keys(seq)
        {'moe1_aux': ('moe1', 'aux_loss'), 'moe2_aux': ('moe2', 'aux_loss')}
    """

    def __init__(
        self,
        moe: SparseMoE,
        in_keys: Sequence[NestedKey],
        out_keys: Sequence[NestedKey],
        *,
        prefix: str = "moe",
    ) -> None:
        super().__init__()
        if not isinstance(moe, SparseMoE):
            raise TypeError(f"moe must be a SparseMoE, got {type(moe).__name__}")
        if not isinstance(prefix, str) or not prefix:
            raise ValueError(f"prefix must be a non-empty string, got {prefix!r}")
        in_keys, out_keys = list(in_keys), list(out_keys)
        if not in_keys:
            raise ValueError("in_keys must name at least one key")
        if not 1 <= len(out_keys) <= 4:
            raise ValueError(f"out_keys must be 1 to 4 keys (output, gates, aux loss, noise), got {out_keys}")
        defaults = [None, (prefix, "gates"), (prefix, "aux_loss"), (prefix, "noise")]
        out_keys = out_keys + defaults[len(out_keys):]
        self.moe = moe
        self.prefix = prefix
        self.in_keys = in_keys
        self.out_keys = out_keys
        self.replay_noise = False
        self.aux_loss_keys: dict[str, NestedKey] = {f"{prefix}_aux": out_keys[2]}
        self.replay_keys: list[NestedKey] = [out_keys[3]]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pieces = [tensordict.get(key) for key in self.in_keys]
        x = pieces[0] if len(pieces) == 1 else torch.cat(pieces, dim=-1)
        out_key, gates_key, aux_key, noise_key = self.out_keys
        noise = None
        if self.replay_noise:
            noise = tensordict.get(noise_key, None)
            if noise is None:
                raise ValueError(f"replay_noise is on but the input has no {noise_key!r} entry to replay")
            if not self.moe.noisy_gating:
                noise = None
        y, gates, aux_loss, used_noise = self.moe(x, noise=noise, return_noise=True)
        tensordict.set(out_key, y)
        tensordict.set(gates_key, gates)
        tensordict.set(aux_key, aux_loss.expand(x.shape[:-1]))
        tensordict.set(noise_key, used_noise)
        return tensordict
