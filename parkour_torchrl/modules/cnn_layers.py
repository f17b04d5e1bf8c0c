"""CPU-fast layers of the student's depth CNN: the same values and state dicts as ``torch.nn``'s.

The depth CNN (EP ``depth_backbone.py``, ``DepthOnlyFCBackbone58x87``) runs on every new
camera frame in the collection and over every iteration's ~77 new frames in the DAgger
update; on CPU some of torch's default kernels for its shapes are several times slower
than the same arithmetic done another way. Each layer here is a drop-in subclass of its
``torch.nn`` layer that takes the faster way where it is sound and torch's own forward
everywhere else (scripting, tracing, compiling), so that a checkpoint or an export does not
see the difference.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["MaxPool2x2", "ImageConv2d"]


class MaxPool2x2(nn.MaxPool2d):
    """``nn.MaxPool2d(2, 2)``, with a faster forward where no gradient flows (the same values).

    Why: on CPU, torch's NCHW ``max_pool2d`` took 34-59 ms for the 16 images of one capture
    (32 x 54 x 83 each, one thread), as long as the convolution before it; the maximum of the
    four strided views of each 2 x 2 window took 7-9 ms and gives the same tensor (a max
    rounds nothing). The collection and a deployed student run without gradients; with them
    (the DAgger update) the forward is ``max_pool2d``'s, whose backward was 2-3x faster than
    that of the views' maximum. NaN propagates in both.

    Examples:
        >>> import torch
        >>> x = torch.randn(2, 3, 9, 8)
        >>> with torch.no_grad():
        ...     torch.equal(MaxPool2x2()(x), nn.MaxPool2d(2, 2)(x))
        True
    """

    def __init__(self) -> None:
        super().__init__(kernel_size=2, stride=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() and x.requires_grad:
            return super().forward(x)
        h, w = x.shape[-2] // 2 * 2, x.shape[-1] // 2 * 2  # floor mode: an odd last row or column is dropped
        return torch.maximum(torch.maximum(x[..., 0:h:2, 0:w:2], x[..., 0:h:2, 1:w:2]),
                             torch.maximum(x[..., 1:h:2, 0:w:2], x[..., 1:h:2, 1:w:2]))


class _ImageConvWeightGrad(torch.autograd.Function):
    # conv2d forward; backward: the weight's and bias's gradients only, as a batched matmul
    # of the output gradient with the image's patches (the image has no gradient)
    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        ctx.save_for_backward(x)
        ctx.kernel, ctx.has_bias = tuple(weight.shape[-2:]), bias is not None
        return nn.functional.conv2d(x, weight, bias)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (x,) = ctx.saved_tensors
        kh, kw = ctx.kernel
        patches = nn.functional.unfold(x, (kh, kw))  # (N, kh * kw, H_out * W_out)
        grad = grad.reshape(*grad.shape[:2], -1)  # (N, C, H_out * W_out)
        grad_weight = torch.bmm(grad, patches.transpose(1, 2)).sum(0).view(grad.shape[1], 1, kh, kw)
        return None, grad_weight, grad.sum((0, 2)) if ctx.has_bias else None


class ImageConv2d(nn.Conv2d):
    """``nn.Conv2d(1, out_channels, kernel_size)`` on an image that needs no gradient, with a faster weight gradient.

    Why: on CPU, oneDNN's weight gradient of a convolution with one input channel ran at
    ~7 GFLOP/s: for the DAgger update's ~77 new frames, ``Conv2d(1, 32, 5)``'s backward
    took ~80 ms against 8 ms for its forward. The same gradient as one contraction of the
    output gradient with the image's 5 x 5 patches is a batched matmul, ~2.5x faster
    (docs/student.md). Where the image needs a gradient, under ``torch.jit`` or
    ``torch.compile``, or without autograd, it is ``nn.Conv2d``'s own forward; the
    parameters and the state dict are ``nn.Conv2d``'s.

    Examples:
        >>> import torch
        >>> conv, ref = ImageConv2d(1, 4, 5), nn.Conv2d(1, 4, 5)
        >>> ref.load_state_dict(conv.state_dict())
        <All keys matched successfully>
        >>> x = torch.rand(3, 1, 12, 10)
        >>> conv(x).square().sum().backward(); ref(x).square().sum().backward()
        >>> torch.allclose(conv.weight.grad, ref.weight.grad, rtol=1e-4, atol=1e-5)
        True
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.jit.is_scripting() or torch.jit.is_tracing() or not self._weight_grad_only(x):
            return self._conv_forward(x, self.weight, self.bias)
        return self._conv_weight_grad(x)

    @torch.jit.unused
    def _weight_grad_only(self, x: torch.Tensor) -> bool:
        return (torch.is_grad_enabled() and self.weight.requires_grad and not x.requires_grad and x.dim() == 4
                and self.in_channels == 1 and self.groups == 1 and self.stride == (1, 1)
                and self.padding == (0, 0) and self.dilation == (1, 1) and not torch.compiler.is_compiling())

    @torch.jit.unused
    def _conv_weight_grad(self, x: torch.Tensor) -> torch.Tensor:
        return _ImageConvWeightGrad.apply(x, self.weight, self.bias)

