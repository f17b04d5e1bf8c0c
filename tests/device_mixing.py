"""Catch device mixing without a GPU: tensors made without a device land on ``meta``.

On a CUDA env every tensor that code makes without naming a device lands on the CPU
and then meets the env's CUDA tensors (``torch.where(active, base.goal_index, goals)``
with ``goals`` on the CPU): a crash at the first step that no CPU run shows, because
there the default device and the env's device are the same. :func:`foreign_default_device`
makes them differ: inside it, a tensor that code in the audited files creates with a
factory (``torch.zeros``, ``torch.tensor``, ...) and no ``device`` is moved to the
``meta`` device, which torch refuses to mix with the CPU tensors of the env exactly as
it refuses to mix CPU and CUDA tensors. 0-dim tensors stay on the CPU (CUDA accepts
CPU scalars), and so does everything the env itself, torch, TorchRL or tensordict
make: only the frames of the audited files are judged.

Meta is stricter in one way: a tensor kept on the host on purpose (statistics read
back with ``.tolist()``) must name ``device="cpu"``, which is the rule these files follow.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator, Sequence

import torch
from torch.overrides import TorchFunctionMode

#: The factories whose result lands on the default device when no ``device`` is named.
FACTORIES = frozenset({
    torch.zeros, torch.ones, torch.full, torch.empty, torch.arange, torch.tensor, torch.as_tensor,
    torch.rand, torch.randn, torch.randint, torch.randperm, torch.linspace, torch.logspace, torch.eye,
})

_TORCH_DIRS = tuple(os.path.dirname(m.__file__) + os.sep for m in (torch,))


class _ForeignDefault(TorchFunctionMode):
    def __init__(self, paths: Sequence[str]):
        super().__init__()
        self._paths = tuple(os.path.abspath(p) for p in paths)
        self.moved: list[str] = []

    def _caller(self) -> str | None:
        frame = sys._getframe(2)
        while frame is not None:
            name = frame.f_code.co_filename
            if name != __file__ and not name.startswith(_TORCH_DIRS):
                return name
            frame = frame.f_back
        return None

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        if func in FACTORIES and kwargs.get("device") is None and isinstance(out, torch.Tensor) \
                and out.device.type == "cpu" and out.dim() > 0 and not (func is torch.as_tensor and args
                                                                        and isinstance(args[0], torch.Tensor)):
            caller = self._caller()
            if caller is not None and caller.startswith(self._paths):
                self.moved.append(f"{os.path.basename(caller)}: {func.__name__}")
                return out.to("meta")
        return out


@contextlib.contextmanager
def foreign_default_device(*paths: str) -> Iterator[_ForeignDefault]:
    """Run the block with device-less factories of files under ``paths`` making ``meta`` tensors.

    Examples:
        >>> import torch, parkour_torchrl.eval as ev, os
        >>> with foreign_default_device(os.path.dirname(ev.__file__)):
        ...     torch.zeros(3).device  # made here, not in the audited files
        device(type='cpu')
    """
    mode = _ForeignDefault(paths)
    with mode:
        yield mode
