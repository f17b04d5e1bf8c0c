"""The env's speed code: packed observation rows, the partial-reset merge, the reset-row cache.

None of it changes what :class:`~parkour_torchrl.envs.ParkourEnv` returns (its tests
compare each against the plain path); each exists because the plain path measured
slower on the CPU at a few hundred envs:

* :class:`PackedLayout`: every observation entry is a column slice of one
  ``(num_envs, D)`` float32 buffer, so that a partial reset is one row scatter and one
  copy instead of one per key, and the output TensorDict is built from one ``split``
  (~240 -> ~110 us a step at 256 envs).
* :func:`merge_partial_reset`: TorchRL's ``EnvBase._reset_proc_data`` merges a partial
  reset with a masked ``where`` over every leaf (~1.5 ms of a 256-env step); when the
  input holds exactly the views the env handed out, the merge is a plain update.
* :class:`TileResetCache`: without spawn jitter and without a forward, every reset on a
  tile starts from the same state, so its observation row is computed once per tile
  and patched with what differs (1.06 -> 0.20 ms a step at 256 envs, ~6 resets a step).
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import torch
from tensordict import TensorDict, TensorDictBase

from parkour_torchrl import layout


class PackedLayout:
    """The column layout of the packed observation buffer, and what is built from it.

    The keys handed out are disjoint views of the buffer, so that a transform writing
    one in place cannot reach another (the critic's proprio is its own slice).

    Args:
        reward_names: the env's reward terms, in ``("reward_terms", name)`` order.

    Attributes:
        slices: key (tuple) -> column slice, in buffer order.
        width: the buffer's number of columns.

    Examples:
        >>> packed = PackedLayout(["tracking_goal_vel", "torques"])
        >>> packed.slices[("reward_terms", "torques")], packed.width
        (slice(269, 270, None), 271)
    """

    def __init__(self, reward_names: Sequence[str]):
        entries = [((layout.PROPRIO_KEY, c), w) for c, w in layout.PROPRIO_DIMS.items()]
        entries += [
            ((layout.HEADING_KEY,), layout.HEADING_DIM),
            ((layout.SCANDOTS_KEY,), layout.SCANDOTS_DIM),
            ((layout.PRIV_PHYS_KEY,), layout.PRIV_PHYS_DIM),
            ((layout.PRIV_ROBOT_KEY,), layout.PRIV_ROBOT_DIM),
            (tuple(layout.CRITIC_PROPRIO_KEY), layout.PROPRIO_DIM),
        ]
        entries += [((layout.REWARD_TERMS_KEY, t), 1) for t in reward_names]
        entries += [(("episode_distance",), 1)]
        self.slices: dict[tuple, slice] = {}
        start = 0
        for key, width in entries:
            self.slices[key] = slice(start, start + width)
            start += width
        self.width = start
        self._widths = [sl.stop - sl.start for sl in self.slices.values()]  # adjacent, in order
        # consecutive keys sharing a parent: (parent key, leaf names), in buffer order
        self._groups: list[tuple[tuple, list[str]]] = []
        for key in self.slices:
            if self._groups and self._groups[-1][0] == key[:-1]:
                self._groups[-1][1].append(key[-1])
            else:
                self._groups.append((key[:-1], [key[-1]]))
        parents = [prefix for prefix, _ in self._groups if prefix]
        assert len(parents) == len(set(parents)), "observation keys of one parent must be adjacent in the layout"
        critic = self.slices[tuple(layout.CRITIC_PROPRIO_KEY)].start
        # the columns a cached reset row is patched in: the actor's and the critic's copy
        self.command_columns, self.joint_pos_columns = (
            (self.slices[(layout.PROPRIO_KEY, name)],
             slice(critic + layout.proprio_slice(name).start, critic + layout.proprio_slice(name).stop))
            for name in ("command", "joint_pos"))
        proprio = [self.slices[(layout.PROPRIO_KEY, c)] for c in layout.PROPRIO_KEYS]
        self._proprio_block = slice(proprio[0].start, proprio[-1].stop)  # the components are adjacent, in layout order
        self._terms_block = (slice(self.slices[(layout.REWARD_TERMS_KEY, reward_names[0])].start,
                                   self.slices[("episode_distance",)].start) if reward_names else None)

    def pack(self, *, proprio: torch.Tensor, heading: torch.Tensor, scandots: torch.Tensor, priv_phys: torch.Tensor,
             priv_robot: torch.Tensor, reward_terms: torch.Tensor | float, episode_distance: torch.Tensor,
             device: torch.device) -> torch.Tensor:
        """One (n, D) float32 buffer of observation rows; ``reward_terms`` (n, num_terms) in layout order."""
        buf = torch.empty(proprio.shape[0], self.width, device=device)
        slices = self.slices
        buf[:, slices[tuple(layout.CRITIC_PROPRIO_KEY)]] = proprio
        buf[:, self._proprio_block] = proprio
        buf[:, slices[(layout.HEADING_KEY,)]] = heading
        buf[:, slices[(layout.SCANDOTS_KEY,)]] = scandots
        buf[:, slices[(layout.PRIV_PHYS_KEY,)]] = priv_phys
        buf[:, slices[(layout.PRIV_ROBOT_KEY,)]] = priv_robot
        if self._terms_block is not None:
            buf[:, self._terms_block] = reward_terms
        buf[:, slices[("episode_distance",)]] = episode_distance
        return buf

    def tensordict(self, buffer: torch.Tensor, extra: Mapping[str, torch.Tensor] | None = None,
                   depth: torch.Tensor | None = None) -> tuple[TensorDict, tuple[torch.Tensor, ...]]:
        """The nested observation TensorDict whose entries are views of ``buffer``, and those views.

        ``extra`` root leaves (the step's reward and done flags, batch-shaped) join the
        same constructor call instead of one validated ``set`` each. One ``split`` makes
        every view and ``TensorDict._new_unsafe`` (tensordict's own constructor for
        trusted inputs, as TorchRL uses it) skips re-validating shapes the layout
        guarantees.
        """
        views = buffer.split(self._widths, dim=1)
        batch_size = torch.Size([buffer.shape[0]])
        root: dict = {}
        position = 0
        for prefix, names in self._groups:
            leaves = dict(zip(names, views[position : position + len(names)]))
            position += len(names)
            node = root
            for part in prefix[:-1]:  # the layout nests at most two levels; kept general
                node = node.setdefault(part, {})
            if prefix:
                node[prefix[-1]] = TensorDict._new_unsafe(leaves, batch_size=batch_size)
            else:
                node.update(leaves)
        if extra is not None:
            root.update(extra)
        if depth is not None:
            root[layout.DEPTH_KEY] = depth
        return TensorDict._new_unsafe(root, batch_size=batch_size), views


def merge_partial_reset(tensordict: TensorDictBase, tensordict_reset: TensorDictBase,
                        handed_out: Mapping[tuple, torch.Tensor] | None, own_keys: set,
                        done_keys: Sequence[str], batch_size: torch.Size) -> TensorDictBase | None:
    """A partial reset's output merged into ``tensordict`` as a plain update, or ``None`` for EnvBase's merge.

    The env's reset returns whole rows whose kept rows are copies of the buffer the
    input's observations are views of, so when every observation leaf of the input is
    a view ``handed_out`` by the env (whatever was written into it in place since), the
    merge equals an update; the done entries and any other leaf are merged as EnvBase
    does (reset rows cleared, other leaves zero-padded there). Anything else (a replaced
    observation tensor, an output of another shape) returns ``None`` without touching
    ``tensordict``: the caller then merges as EnvBase does.

    Args:
        tensordict: the input of the reset (with its ``"_reset"`` mask).
        tensordict_reset: the reset's output.
        handed_out: key -> the views the env's last output held.
        own_keys: the keys the env's output holds (observations, done flags, ``"_reset"``).
        done_keys: the done entries.
        batch_size: the env's.
    """
    reset = None if tensordict is None else tensordict.get("_reset", None)
    if (handed_out is None or reset is None or reset.shape != (*batch_size, 1) or reset.dtype != torch.bool
            or tensordict.batch_size != batch_size):
        return None
    # one pass over the input's leaves (a nested get per handed-out key cost ~50 us more):
    # every handed-out view must be there, unchanged in identity; leaves only the
    # input holds (e.g. the last action) are zeroed in the reset rows, as EnvBase pads them
    extras = []
    seen = 0
    for key, value in tensordict.items(True, True):
        key_tuple = key if isinstance(key, tuple) else (key,)
        view = handed_out.get(key_tuple)
        if view is not None:
            if value is not view:
                return None
            seen += 1
        elif key_tuple not in own_keys:
            if not isinstance(value, torch.Tensor) or value.shape[:1] != batch_size:
                return None
            extras.append((key, value))
    if seen != len(handed_out):
        return None
    tensordict.pop("_reset")
    keep = ~reset
    for key in done_keys:
        done = tensordict.get(key, None)
        tensordict_reset.set(key, done & keep if done is not None else torch.zeros_like(reset))
    for key, value in extras:
        mask = keep.reshape(keep.shape[0], *([1] * (value.ndim - 1))).to(value.device)
        tensordict.set(key, torch.where(mask, value, torch.zeros((), dtype=value.dtype, device=value.device)))
    return tensordict.update(tensordict_reset)


class TileResetCache:
    """Observation rows of robots just placed, computed once per terrain tile.

    Valid only where every reset on a tile starts from the same state (no spawn jitter,
    no forward at reset): the row then differs between resets only in what the caller
    patches in afterwards (the command, the reset joint noise, e_phys). The reset joint
    noise changes only the joint_pos columns: the feet are in the air, without contacts.

    Args:
        num_tiles: tiles of the grid (row * num_cols + col indexes them).
        width: the packed row's width.
        dtype, device: of the scandot heights (the simulator's).
    """

    def __init__(self, num_tiles: int, width: int, dtype: torch.dtype, device: torch.device):
        self.rows = torch.zeros(num_tiles, width, device=device)
        self.scan_heights = torch.zeros(num_tiles, layout.SCANDOTS_DIM, dtype=dtype, device=device)
        self.known = torch.zeros(num_tiles, dtype=torch.bool, device=device)

    def lookup(self, tiles: torch.Tensor, env_ids: torch.Tensor, fresh: Callable[[torch.Tensor], torch.Tensor],
               scan_heights: torch.Tensor) -> torch.Tensor:
        """The cached rows of ``tiles`` (a new tensor), computing the unknown ones with ``fresh``.

        ``fresh(ids)`` computes the rows of envs ``ids`` from the state and writes their
        ground heights into ``scan_heights`` (the env's buffer), which the cache keeps
        per tile and writes back into ``scan_heights[env_ids]``.
        """
        unknown = ~self.known[tiles]
        if unknown.any():
            self.rows[tiles[unknown]] = fresh(env_ids[unknown])
            self.scan_heights[tiles[unknown]] = scan_heights[env_ids[unknown]]
            self.known[tiles[unknown]] = True
        rows = self.rows[tiles]
        scan_heights[env_ids] = self.scan_heights[tiles]
        return rows
