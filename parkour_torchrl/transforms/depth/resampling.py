"""The resampling maths of the blur and resize steps, as OpenCV computes them.

:func:`gaussian_kernel_weights` (``cv2.getGaussianKernel``), :func:`area_resize_matrix`
(``cv2.resize(..., INTER_AREA)`` along one axis) and the banded windows through which
:class:`~parkour_torchrl.transforms.DepthResize` applies both as a few matrix products.
"""

from __future__ import annotations

import dataclasses
import math

import torch

__all__ = ["area_resize_matrix", "gaussian_kernel_weights"]


def gaussian_kernel_weights(kernel_size: int, sigma: torch.Tensor) -> torch.Tensor:
    """1-D Gaussian kernels, one per sigma, computed as OpenCV's ``getGaussianKernel``.

    Args:
        kernel_size: odd number of taps.
        sigma: tensor of standard deviations (> 0), any shape ``S``.

    Returns:
        Float64 tensor of shape ``S + (kernel_size,)``, each row summing to 1.

    Examples:
        >>> w = gaussian_kernel_weights(3, torch.tensor([1.0]))
        >>> [round(v, 4) for v in w[0].tolist()]
        [0.2741, 0.4519, 0.2741]
    """
    if kernel_size < 1 or kernel_size % 2 == 0:
        raise ValueError(f"kernel_size must be a positive odd integer, got {kernel_size}")
    sigma = sigma.to(torch.float64)
    taps = torch.arange(kernel_size, dtype=torch.float64, device=sigma.device) - (kernel_size - 1) / 2
    weights = torch.exp(-0.5 * taps**2 / sigma[..., None] ** 2)
    return weights / weights.sum(-1, keepdim=True)


def area_resize_matrix(in_size: int, out_size: int) -> torch.Tensor:
    """The ``(out_size, in_size)`` matrix of OpenCV ``INTER_AREA`` downscaling along one axis.

    Output pixel ``i`` averages the source interval ``[i * s, (i + 1) * s)``,
    ``s = in_size / out_size``, each source pixel weighted by the length of its
    overlap; slivers under 1e-3 px are ignored, as in OpenCV's
    ``computeResizeAreaTab``. Resizing an image ``X`` is ``A_h @ X @ A_w.T``.

    Args:
        in_size: source length.
        out_size: target length, ``1 <= out_size <= in_size``.

    Returns:
        Float64 tensor of shape ``(out_size, in_size)`` whose rows sum to 1.

    Examples:
        >>> area_resize_matrix(4, 2)
        tensor([[0.5000, 0.5000, 0.0000, 0.0000],
                [0.0000, 0.0000, 0.5000, 0.5000]], dtype=torch.float64)
    """
    if not 1 <= out_size <= in_size:
        raise ValueError(f"area resize only downsamples: need 1 <= out_size <= in_size, got {out_size} and {in_size}")
    scale = 1.0 / (out_size / in_size)  # as cv::resize derives it from the inverse scale
    matrix = torch.zeros(out_size, in_size, dtype=torch.float64)
    for i in range(out_size):
        start = i * scale
        stop = start + scale
        cell = min(scale, in_size - start)
        first, last = math.ceil(start), math.floor(stop)
        last = min(last, in_size - 1)
        first = min(first, last)
        if first - start > 1e-3:
            matrix[i, first - 1] = (first - start) / cell
        matrix[i, first:last] = 1.0 / cell
        if stop - last > 1e-3:
            matrix[i, last] = min(min(stop - last, 1.0), cell) / cell
    return matrix


# Output pixels per window of a banded product: ~30 keeps each window's
# input span near the block period of the paper's sizes (45 -> 29 columns,
# 52 -> 29 rows) while the products stay large enough to run efficiently.
_WINDOW_OUTPUTS = 32


def _reflect_neighbour_sums(size: int, radius: int) -> torch.Tensor:
    """``(radius + 1, size, size)`` float64: identity, then for each shift ``s`` the
    sum of the shifts by ``-s`` and ``+s`` with ``BORDER_REFLECT_101`` borders."""
    matrices = torch.zeros(radius + 1, size, size, dtype=torch.float64)
    index = torch.arange(size)
    matrices[0, index, index] = 1.0
    ones = torch.ones(size, dtype=torch.float64)
    for shift in range(1, radius + 1):
        for source in (index - shift, index + shift):
            source = source.abs()
            source = torch.where(source > size - 1, 2 * (size - 1) - source, source)
            matrices[shift].index_put_((index, source), ones, accumulate=True)
    return matrices


@dataclasses.dataclass(frozen=True)
class _Window:
    """Outputs ``[start, stop)`` of a banded product read inputs ``[in_start, in_start + matrices.shape[-1])``."""

    start: int
    stop: int
    in_start: int
    matrices: torch.Tensor  # (terms, stop - start, width)


def _banded_windows(matrices: torch.Tensor, outputs_per_window: int, device, dtype) -> list[_Window]:
    """Splits ``(terms, out, in)`` banded matrices into windows of equal input width."""
    terms, out_size, in_size = matrices.shape
    support = (matrices != 0).any(0)
    count = max(1, round(out_size / outputs_per_window))
    bounds = [round(i * out_size / count) for i in range(count + 1)]
    spans = []
    for start, stop in zip(bounds[:-1], bounds[1:]):
        used = support[start:stop].any(0).nonzero().squeeze(1)
        spans.append((start, stop, int(used.min()), int(used.max()) + 1))
    # One width for all windows (slid inwards at the far border) keeps the products alike.
    width = max(hi - lo for _, _, lo, hi in spans)
    windows = []
    for start, stop, lo, _ in spans:
        lo = min(lo, in_size - width)
        block = matrices[:, start:stop, lo : lo + width].to(torch.float32)  # OpenCV stores the weights as float
        windows.append(_Window(start, stop, lo, block.to(device=device, dtype=dtype).contiguous()))
    return windows


def _window_matrices(window: _Window, taps: torch.Tensor | None) -> torch.Tensor:
    """The window's ``(outputs, width)`` matrix, shared, or ``(N, outputs, width)``, one per image."""
    if taps is None:
        return window.matrices[0]
    terms = window.matrices.shape[0]
    # Each image's own matrix: sum_s taps[n, s] * matrices[s].
    return (taps @ window.matrices.reshape(terms, -1)).view(-1, *window.matrices.shape[1:])


def _apply_window(window: _Window, images: torch.Tensor, matrices: torch.Tensor, dim: int) -> torch.Tensor:
    """One window of the banded product along ``dim`` (-2: rows, -1: columns) of ``(N, H, W)`` images."""
    source = images.narrow(dim, window.in_start, window.matrices.shape[-1])
    if matrices.ndim == 2:  # shared by every image: one broadcast product
        return torch.matmul(matrices, source) if dim == -2 else torch.matmul(source, matrices.T)
    return torch.bmm(matrices, source) if dim == -2 else torch.bmm(source, matrices.transpose(1, 2))
