"""The camera artifacts of the train-mode pipeline: contours at depth jumps, rectangular holes."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torchrl.data import TensorSpec

from parkour_torchrl.transforms.depth._common import (
    _check_image,
    _keys_or_default,
    _KeywiseCallMixin,
    _spec_with_fill,
)
from parkour_torchrl.transforms.depth.config import (
    ARTIFACT_HEIGHT_MEAN_STD,
    ARTIFACT_PROB,
    ARTIFACT_WIDTH_MEAN_STD,
    CONTOUR_PROB,
    CONTOUR_THRESHOLD,
    MAX_DEPTH_M,
    _check_number,
)
from parkour_torchrl.transforms.stochastic import StochasticTransform

__all__ = ["DepthContourArtifacts", "DepthRectangleArtifacts"]


class DepthContourArtifacts(_KeywiseCallMixin, StochasticTransform):
    """Sets depth edges to the far value in a random subset of images.

    Each image (each ``(H, W)`` plane) is chosen independently with probability
    ``prob``; in a chosen image every pixel whose depth differs from one of its
    four neighbours by more than ``threshold`` metres (the forward-difference
    depth gradient, in m/px) becomes ``fill_value``, so both sides of a depth
    jump are marked. The paper does not say which gradient operator it uses;
    central differences would halve a one-pixel step and miss most edges under
    a 1.0 m threshold, hence forward differences.

    Args:
        threshold: gradient magnitude above which a pixel is an edge (m/px), > 0.
        prob: probability that an image gets contour artifacts, in [0, 1].
        fill_value: depth written on the edges; defaults to the far clip 3.0 m.
        in_keys: depth entries; defaults to ``["depth"]``.
        out_keys: defaults to ``in_keys``.
        inplace: write into the input tensor instead of a copy. Only safe when
            nothing else holds that tensor; :func:`make_depth_pipeline` sets it
            for the steps after the clip, whose outputs the pipeline owns.
        seed: optional generator seed.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> depth = torch.ones(1, 6, 6)
        >>> depth[..., 3:] = 2.5  # a 1.5 m step between columns 2 and 3
        >>> out = DepthContourArtifacts(prob=1.0)(TensorDict(depth=depth))["depth"]
        >>> out[0, 0].tolist()
        [1.0, 1.0, 3.0, 3.0, 2.5, 2.5]
        >>> torch.equal(DepthContourArtifacts(prob=0.0)(TensorDict(depth=depth))["depth"], depth)
        True
    """

    def __init__(
        self,
        threshold: float = CONTOUR_THRESHOLD,
        prob: float = CONTOUR_PROB,
        fill_value: float = MAX_DEPTH_M,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        *,
        inplace: bool = False,
        seed: int | None = None,
    ) -> None:
        self.inplace = bool(inplace)
        self.threshold = _check_number("threshold", threshold, low=0.0)
        if self.threshold == 0.0:
            raise ValueError("threshold must be > 0, got 0")
        self.prob = _check_number("prob", prob, low=0.0, high=1.0)
        self.fill_value = _check_number("fill_value", fill_value)
        in_keys, out_keys = _keys_or_default(in_keys, out_keys)
        super().__init__(in_keys=in_keys, out_keys=out_keys, seed=seed)

    def _choose_images(self, num_images: int, device: torch.device) -> torch.Tensor | None:
        """Indices of the images that get contours this call, or ``None`` (the step's only random draw)."""
        if not self.noise_enabled or self.prob == 0.0:
            return None
        chosen = torch.rand(num_images, generator=self.generator(device), device=device)
        index = (chosen < self.prob).nonzero().squeeze(1)
        return index if index.numel() > 0 else None

    def _edge_weights(self, images: torch.Tensor) -> torch.Tensor:
        """``(N, H, W)`` float 1.0 on the pixels of a depth jump above the threshold, else 0.0.

        A float mask rather than a bool one: on CPU, torch's comparisons that
        produce bools and ``masked_fill``/``where`` with a bool mask run 3-10x
        slower than the float ops used here.
        """
        jump_x = (images[:, :, 1:] - images[:, :, :-1]).abs_()
        jump_y = (images[:, 1:, :] - images[:, :-1, :]).abs_()
        # The largest jump to any of the four neighbours: both pixels of a jump belong to the contour.
        largest = torch.zeros_like(images)
        largest[:, :, 1:] = jump_x
        torch.maximum(largest[:, :, :-1], jump_x, out=largest[:, :, :-1])
        torch.maximum(largest[:, 1:, :], jump_y, out=largest[:, 1:, :])
        torch.maximum(largest[:, :-1, :], jump_y, out=largest[:, :-1, :])
        return largest.gt_(self.threshold)

    def _paint(self, images: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        # lerp with weights exactly 0 or 1 returns exactly the input or the fill value.
        fill = torch.tensor(self.fill_value, dtype=images.dtype, device=images.device)
        return torch.lerp(images, fill, weights)

    def _apply_transform(self, depth: torch.Tensor) -> torch.Tensor:
        _check_image(type(self).__name__, depth)
        height, width = depth.shape[-2:]
        images = depth.reshape(-1, height, width)
        # Only the chosen images (10 % by default) pay for the gradient.
        index = self._choose_images(images.shape[0], depth.device)
        if index is None:
            return depth
        selected = images.index_select(0, index)
        selected = self._paint(selected, self._edge_weights(selected))
        if self.inplace:
            return images.index_copy_(0, index, selected).view(depth.shape)
        return images.index_copy(0, index, selected).view(depth.shape)

    def _transform_image_spec(self, spec: TensorSpec) -> TensorSpec:
        return _spec_with_fill(spec, self.fill_value)

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, threshold={self.threshold}, prob={self.prob}, fill_value={self.fill_value}"


def _bernoulli_positions(count: int, prob: float, generator: torch.Generator, device: torch.device) -> torch.Tensor:
    """Sorted indices in [0, count) of independent Bernoulli(prob) successes.

    Drawing one uniform per pixel costs more than the rest of the depth pipeline
    on CPU (3.6 M draws for a 256-image batch); drawing the geometric gaps
    between successes gives the same distribution with about count * prob draws.
    """
    if count == 0 or prob == 0.0:
        return torch.zeros(0, dtype=torch.long, device=device)
    if prob == 1.0:
        return torch.arange(count, device=device)
    log_q = math.log1p(-prob)
    chunks = []
    start = 0
    while start < count:
        expected = (count - start) * prob
        draws = int(expected + 6.0 * math.sqrt(expected) + 16)
        u = torch.rand(draws, generator=generator, device=device, dtype=torch.float64)
        # Failures before each success: Geometric(prob) on {0, 1, ...}.
        failures = torch.floor(torch.log1p(-u) / log_q)
        positions = start + torch.cumsum(failures + 1.0, 0) - 1.0
        inside = positions < count
        chunks.append(positions[inside].long())
        if not bool(inside[-1]):
            break
        start = int(positions[-1].item()) + 1
    return torch.cat(chunks)


# Upper bounds (px, of the larger side) of the rectangle size classes painted together.
_RECTANGLE_SIZE_CLASSES = (2, 4, 7)


class DepthRectangleArtifacts(_KeywiseCallMixin, StochasticTransform):
    """Random rectangular holes, as a stereo depth camera produces.

    Every pixel independently starts an artifact with probability ``prob``;
    the artifact is a rectangle centred on that pixel whose height and width are
    drawn from normal distributions (``height_mean_std``, ``width_mean_std``,
    in pixels), rounded to whole pixels (draws below 0.5 px give no artifact) and
    cut at the image border. Its pixels are set to ``fill_value``. The paper
    does not say which value an artifact holds; we use the far clip value, the
    value the contour step also writes.

    Args:
        prob: per-pixel start probability, in [0, 1] (default 0.001).
        height_mean_std: (mean, std) of the height in px; std >= 0.
        width_mean_std: (mean, std) of the width in px; std >= 0.
        fill_value: depth written inside artifacts (default 3.0 m).
        in_keys: depth entries; defaults to ``["depth"]``.
        out_keys: defaults to ``in_keys``.
        inplace: write into the input tensor instead of a copy (see
            :class:`DepthContourArtifacts`).
        seed: optional generator seed.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> t = DepthRectangleArtifacts(prob=0.01, seed=0)
        >>> out = t(TensorDict(depth=torch.ones(8, 1, 104, 135)))["depth"]
        >>> bool((out == 3.0).any()), bool((out == 1.0).any())
        (True, True)
    """

    def __init__(
        self,
        prob: float = ARTIFACT_PROB,
        height_mean_std: tuple[float, float] = ARTIFACT_HEIGHT_MEAN_STD,
        width_mean_std: tuple[float, float] = ARTIFACT_WIDTH_MEAN_STD,
        fill_value: float = MAX_DEPTH_M,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        *,
        inplace: bool = False,
        seed: int | None = None,
    ) -> None:
        self.inplace = bool(inplace)
        self.prob = _check_number("prob", prob, low=0.0, high=1.0)
        self.height_mean_std = self._check_mean_std("height_mean_std", height_mean_std)
        self.width_mean_std = self._check_mean_std("width_mean_std", width_mean_std)
        self.fill_value = _check_number("fill_value", fill_value)
        in_keys, out_keys = _keys_or_default(in_keys, out_keys)
        super().__init__(in_keys=in_keys, out_keys=out_keys, seed=seed)

    @staticmethod
    def _check_mean_std(name: str, value) -> tuple[float, float]:
        if not isinstance(value, (tuple, list)) or len(value) != 2:
            raise ValueError(f"{name} must be a (mean, std) pair, got {value!r}")
        mean = _check_number(f"{name}[0] (mean)", value[0])
        std = _check_number(f"{name}[1] (std)", value[1], low=0.0)
        return mean, std

    def _apply_transform(self, depth: torch.Tensor) -> torch.Tensor:
        _check_image(type(self).__name__, depth)
        if not self.noise_enabled or self.prob == 0.0 or depth.numel() == 0:
            return depth
        device = depth.device
        height, width = depth.shape[-2:]
        generator = self.generator(device)
        starts = _bernoulli_positions(depth.numel(), self.prob, generator, device)
        if starts.numel() == 0:
            return depth
        n = starts.numel()
        sizes = torch.randn(2, n, generator=generator, device=device, dtype=torch.float64)
        rect_h = torch.round(self.height_mean_std[0] + self.height_mean_std[1] * sizes[0]).clamp_min(0).long()
        rect_w = torch.round(self.width_mean_std[0] + self.width_mean_std[1] * sizes[1]).clamp_min(0).long()
        plane = height * width
        image = torch.div(starts, plane, rounding_mode="floor")
        row = torch.div(starts % plane, width, rounding_mode="floor")
        col = starts % width
        top = (row - rect_h // 2).clamp(0, height)
        bottom = (row - rect_h // 2 + rect_h).clamp(0, height)
        left = (col - rect_w // 2).clamp(0, width)
        right = (col - rect_w // 2 + rect_w).clamp(0, width)
        out = depth if self.inplace else depth.clone()
        visible = ((bottom > top) & (right > left)).nonzero().squeeze(1)
        if visible.numel() == 0:
            return out
        image, top, bottom, left, right = (x[visible] for x in (image, top, bottom, left, right))
        # Address pixels by storage offset through a flat view of the storage: one
        # index tensor instead of one expanded grid per dimension, and it writes
        # into strided inputs (the crop's view) without a copy, so that inplace
        # really writes into the input.
        strides = out.stride()
        base = torch.full_like(image, out.storage_offset())
        if out.ndim > 2:
            for index, stride in zip(torch.unravel_index(image, out.shape[:-2]), strides[:-2]):
                base += index * stride
        storage_numel = out.untyped_storage().nbytes() // out.element_size()
        flat = out.as_strided((storage_numel,), (1,), 0)
        # Paint the rectangles a size class at a time: each gets a grid of the
        # largest height x width of its class, clamped into the rectangle (the
        # repeats rewrite the same pixels). One grid for all would be sized by the
        # rare 15-px rectangles of the N(3, 3) tail, ~10x the pixels painted.
        extent = torch.maximum(bottom - top, right - left)
        classes = torch.bucketize(extent, torch.tensor(_RECTANGLE_SIZE_CLASSES, device=device))
        for size_class in torch.unique(classes).tolist():
            members = (classes == size_class).nonzero().squeeze(1)
            self._paint(flat, base[members], top[members], bottom[members], left[members], right[members], strides)
        return out

    def _paint(self, flat, base, top, bottom, left, right, strides) -> None:
        device = flat.device
        max_h = int((bottom - top).max().item())
        max_w = int((right - left).max().item())
        rows = torch.minimum(top[:, None] + torch.arange(max_h, device=device), bottom[:, None] - 1)
        cols = torch.minimum(left[:, None] + torch.arange(max_w, device=device), right[:, None] - 1)
        offsets = base[:, None, None] + rows[:, :, None] * strides[-2] + cols[:, None, :] * strides[-1]
        flat.index_fill_(0, offsets.reshape(-1), self.fill_value)

    def _transform_image_spec(self, spec: TensorSpec) -> TensorSpec:
        return _spec_with_fill(spec, self.fill_value)

    def extra_repr(self) -> str:
        return (
            f"{super().extra_repr()}, prob={self.prob}, height_mean_std={self.height_mean_std}, "
            f"width_mean_std={self.width_mean_std}, fill_value={self.fill_value}"
        )
