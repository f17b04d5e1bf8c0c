"""A first layer that computes its input's gradient only where the input is trained.

The teacher's actor reads a 591-wide input of which only the 52 columns of the
scandots and physics latents come from trained encoders; the rest are observations.
Autograd's ``Linear`` backward still multiplies the output gradient by the whole weight
to get a gradient for all 591 columns, and the concatenation then drops 539 of them
(about 10% of the teacher's PPO update on a CPU: ``docs/performance.md``).
:class:`InputColumnsGradLinear` computes the input gradient of the named
columns only (zeros elsewhere), and the weight and bias gradients as ``Linear`` does.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["InputColumnsGradLinear", "limit_input_gradient"]


class _LinearInputColumnsGrad(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias, columns: slice):
        ctx.save_for_backward(x, weight)
        ctx.columns = columns
        ctx.has_bias = bias is not None
        return F.linear(x, weight, bias)

    @staticmethod
    def backward(ctx, grad_out):
        x, weight = ctx.saved_tensors
        grad_x = grad_weight = grad_bias = None
        if ctx.needs_input_grad[0]:
            grad_x = grad_out.new_zeros(x.shape)
            grad_x[..., ctx.columns] = grad_out @ weight[:, ctx.columns]
        flat_grad = grad_out.reshape(-1, grad_out.shape[-1])
        if ctx.needs_input_grad[1]:
            grad_weight = flat_grad.T @ x.reshape(-1, x.shape[-1])
        if ctx.has_bias and ctx.needs_input_grad[2]:
            grad_bias = flat_grad.sum(0)
        return grad_x, grad_weight, grad_bias, None


class InputColumnsGradLinear(nn.Linear):
    """``nn.Linear`` whose input gradient is computed for ``grad_columns`` only (zero elsewhere).

    The forward pass, the parameters (and so the state dict) and their gradients are
    ``nn.Linear``'s. Use it only where no other input column needs a gradient.

    Args:
        in_features, out_features, bias: as for ``nn.Linear``.
        grad_columns: the input columns whose gradient is computed.

    Examples:
        >>> import torch
        >>> layer = InputColumnsGradLinear(6, 4, grad_columns=slice(2, 4))
        >>> x = torch.randn(3, 6, requires_grad=True)
        >>> layer(x).sum().backward()
        >>> bool((x.grad[:, :2] == 0).all() and (x.grad[:, 4:] == 0).all() and (x.grad[:, 2:4] != 0).all())
        True
    """

    def __init__(self, in_features: int, out_features: int, bias: bool = True, *, grad_columns: slice,
                 device=None, dtype=None) -> None:
        super().__init__(in_features, out_features, bias=bias, device=device, dtype=dtype)
        if not isinstance(grad_columns, slice) or grad_columns.step not in (None, 1):
            raise ValueError(f"grad_columns must be a contiguous slice, got {grad_columns!r}")
        start, stop, _ = grad_columns.indices(in_features)
        if not 0 <= start < stop <= in_features:
            raise ValueError(f"grad_columns {grad_columns} selects no columns of an input of width {in_features}")
        self.grad_columns = slice(start, stop)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not torch.is_grad_enabled():
            return F.linear(x, self.weight, self.bias)
        return _LinearInputColumnsGrad.apply(x, self.weight, self.bias, self.grad_columns)

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, grad_columns={self.grad_columns.start}:{self.grad_columns.stop}"


def limit_input_gradient(net: nn.Module, grad_columns: slice) -> nn.Module:
    """Replace the first ``nn.Linear`` of ``net`` by an :class:`InputColumnsGradLinear` holding the same parameters.

    Returns:
        ``net``, changed in place (its state dict keys are unchanged).

    Examples:
        >>> from torchrl.modules import MLP
        >>> net = limit_input_gradient(MLP(in_features=8, out_features=2, num_cells=[4]), slice(0, 3))
        >>> type(net[0]).__name__
        'InputColumnsGradLinear'
    """
    for parent in net.modules():
        for name, child in parent.named_children():
            if type(child) is nn.Linear:
                layer = InputColumnsGradLinear(child.in_features, child.out_features, child.bias is not None,
                                               grad_columns=grad_columns, device=child.weight.device,
                                               dtype=child.weight.dtype)
                layer.weight, layer.bias = child.weight, child.bias
                setattr(parent, name, layer)
                return net
    raise ValueError(f"{type(net).__name__} holds no nn.Linear to limit")
