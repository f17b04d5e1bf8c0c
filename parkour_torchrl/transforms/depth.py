"""The depth image pipeline of the paper (Sec. "Depth Image Pipeline", Fig. 3).

Metric depth of shape ``(..., H, W)`` (the env writes ``(..., 1, 120, 160)``)
goes through, in order:

1. clip to [0.15, 3.0] m (TorchRL's :class:`~torchrl.envs.ClipTransform`);
2. :class:`DepthContourArtifacts`: with probability 0.1 per image, pixels where
   the depth gradient exceeds 1.0 m/px are set to the far value;
3. :class:`DepthCrop`: 20 px off the left, 5 right, 16 bottom, 0 top;
4. :class:`DepthRectangleArtifacts`: each pixel starts a rectangle with
   probability 0.001, height and width ~ N(3, 3) px;
5. :class:`DepthGaussianBlur`: kernel 3, sigma ~ U(0.1, 2.0) per image;
6. :class:`DepthResize`: to 58 x 87 (H x W) with OpenCV's ``INTER_AREA``;
7. :class:`DepthNormalize`: (d - mid) / (max - min), i.e. [-0.5, 0.5].

:func:`make_depth_pipeline` assembles them into a :class:`DepthPipeline`, a
``Compose`` that runs steps 1-3 and steps 5-6 fused (same random draws, same
result to float rounding, about half the CPU time of the steps run one by one);
deploy mode skips steps 2 and 4 and blurs with a fixed sigma, as the paper does
on the robot.
:func:`process_depth_frame` is the same deploy pipeline on one numpy frame
with OpenCV, for the robot side.

Every step works on any number of leading dimensions (each ``(H, W)`` plane is
one image), in batched torch ops on CPU or CUDA, with no Python loop over
images.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import ClipTransform, Compose, ObservationNorm, ObservationTransform

from parkour_torchrl import layout
from parkour_torchrl.transforms.stochastic import ApplyOnResetMixin, StochasticTransform, present_entries, set_noise_seed

__all__ = [
    "DepthContourArtifacts",
    "DepthCrop",
    "DepthGaussianBlur",
    "DepthNormalize",
    "DepthPipeline",
    "DepthPipelineConfig",
    "DepthRectangleArtifacts",
    "DepthResize",
    "area_resize_matrix",
    "gaussian_kernel_weights",
    "make_depth_pipeline",
    "process_depth_frame",
]

# Paper figures of the depth pipeline (SPEC.md section 5, Table II).
MIN_DEPTH_M = 0.15
MAX_DEPTH_M = 3.0
CONTOUR_THRESHOLD = 1.0  # metres per pixel
CONTOUR_PROB = 0.1
CROP_LEFT, CROP_RIGHT, CROP_TOP, CROP_BOTTOM = 20, 5, 0, 16
ARTIFACT_PROB = 0.001
ARTIFACT_HEIGHT_MEAN_STD = (3.0, 3.0)
ARTIFACT_WIDTH_MEAN_STD = (3.0, 3.0)
BLUR_KERNEL_SIZE = 3
BLUR_SIGMA_RANGE = (0.1, 2.0)

_DEFAULT_KEYS = [layout.DEPTH_KEY]


def _check_number(name: str, value, *, low: float | None = None, high: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"{name} must be >= {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"{name} must be <= {high}, got {value!r}")
    return float(value)


def _check_int(name: str, value, *, low: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def _check_image(name: str, value: torch.Tensor) -> None:
    if value.ndim < 2:
        raise ValueError(f"{name} expects images of shape (..., H, W), got shape {tuple(value.shape)}")
    if not value.dtype.is_floating_point:
        raise ValueError(f"{name} expects floating-point depth, got dtype {value.dtype}")


class _KeywiseCallMixin:
    """``_call``/``forward`` that apply ``_apply_transform`` to every in_key.

    Unlike ``Transform._call`` it never lets two keys share memory: when a step
    returns its input (noise disabled) or a view of it (the crop) and writes it
    to a different ``out_key``, the result is copied, so that editing one entry
    in place never changes the other.
    """

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        for _, in_key, out_key, value in present_entries(self, next_tensordict):
            result = self._apply_transform(value)
            if out_key != in_key and result.untyped_storage().data_ptr() == value.untyped_storage().data_ptr():
                result = result.clone(memory_format=torch.contiguous_format)
            next_tensordict.set(out_key, result)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        keys = set(observation_spec.keys(True, True))
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            if in_key not in keys:
                raise KeyError(f"{type(self).__name__}: in_key {in_key!r} is not in the observation spec")
            spec = observation_spec[in_key].clone()
            if len(spec.shape) < 2:
                raise ValueError(
                    f"{type(self).__name__}: {in_key!r} must hold images (..., H, W), spec shape is {tuple(spec.shape)}"
                )
            observation_spec[out_key] = self._transform_image_spec(spec)
        return observation_spec

    def _transform_image_spec(self, spec: TensorSpec) -> TensorSpec:
        return spec


def _spec_through(transform, spec: TensorSpec) -> TensorSpec:
    """Spec of a deterministic, shape-changing, order-preserving step.

    Like TorchRL's ``Resize``/``Crop``: a ``Bounded`` box is mapped by applying
    the step to its bounds (valid because crop is a selection and area resize a
    convex combination); other specs only get the new shape.
    """
    if isinstance(spec, Bounded):
        low = transform._apply_transform(spec.space.low)
        high = transform._apply_transform(spec.space.high)
        return Bounded(low=low, high=high, shape=low.shape, dtype=spec.dtype, device=spec.device)
    shape = transform._apply_transform(torch.zeros(spec.shape, dtype=spec.dtype)).shape
    return Unbounded(shape=shape, dtype=spec.dtype, device=spec.device)


def _spec_with_fill(spec: TensorSpec, fill_value: float) -> TensorSpec:
    # A fill value outside a Bounded box would break the box: widen it to Unbounded.
    if isinstance(spec, Bounded) and not (
        bool((spec.space.low <= fill_value).all()) and bool((spec.space.high >= fill_value).all())
    ):
        return Unbounded(shape=spec.shape, dtype=spec.dtype, device=spec.device)
    return spec


def _keys_or_default(in_keys, out_keys):
    if in_keys is None:
        in_keys = list(_DEFAULT_KEYS)
    if out_keys is None:
        out_keys = in_keys
    return in_keys, out_keys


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


class DepthCrop(_KeywiseCallMixin, ApplyOnResetMixin, ObservationTransform):
    """Crops a fixed number of pixels off each border of depth images.

    TorchRL's ``Crop`` needs torchvision and takes a window, not margins; this
    is plain slicing: written back to its own key the result is a view of the
    input, as ``Crop``'s is; written to another key it is a copy.

    Args:
        left: columns removed on the left (default 20).
        right: columns removed on the right (default 5).
        top: rows removed at the top (default 0).
        bottom: rows removed at the bottom (default 16).
        in_keys: depth entries; defaults to ``["depth"]``.
        out_keys: defaults to ``in_keys``.

    Raises:
        ValueError: a negative margin, or margins that leave no pixel of the
            image they are applied to (checked on the spec and on every call).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> DepthCrop()(TensorDict(depth=torch.zeros(4, 1, 120, 160)))["depth"].shape
        torch.Size([4, 1, 104, 135])
    """

    def __init__(
        self,
        left: int = CROP_LEFT,
        right: int = CROP_RIGHT,
        top: int = CROP_TOP,
        bottom: int = CROP_BOTTOM,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        self.left = _check_int("left", left)
        self.right = _check_int("right", right)
        self.top = _check_int("top", top)
        self.bottom = _check_int("bottom", bottom)
        in_keys, out_keys = _keys_or_default(in_keys, out_keys)
        super().__init__(in_keys=in_keys, out_keys=out_keys)

    def _apply_transform(self, depth: torch.Tensor) -> torch.Tensor:
        if depth.ndim < 2:
            raise ValueError(f"DepthCrop expects images of shape (..., H, W), got shape {tuple(depth.shape)}")
        height, width = depth.shape[-2:]
        if self.top + self.bottom >= height:
            raise ValueError(
                f"crop top={self.top} + bottom={self.bottom} leaves no row of an image of height {height}"
            )
        if self.left + self.right >= width:
            raise ValueError(
                f"crop left={self.left} + right={self.right} leaves no column of an image of width {width}"
            )
        return depth[..., self.top : height - self.bottom, self.left : width - self.right]

    def _transform_image_spec(self, spec: TensorSpec) -> TensorSpec:
        return _spec_through(self, spec)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(left={self.left}, right={self.right}, top={self.top}, "
            f"bottom={self.bottom}, in_keys={self.in_keys}, out_keys={self.out_keys})"
        )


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


class DepthGaussianBlur(_KeywiseCallMixin, StochasticTransform):
    """Gaussian blur with a random sigma per image, matching ``cv2.GaussianBlur``.

    Each ``(H, W)`` plane gets its own ``sigma ~ U(sigma[0], sigma[1])`` and is
    blurred with the separable ``kernel_size``-tap kernel that
    ``cv2.GaussianBlur(img, (k, k), sigma)`` uses, borders reflected as
    ``BORDER_REFLECT_101``; the results agree with OpenCV to float32 rounding.
    A single number for ``sigma`` gives a fixed, deterministic blur that
    :func:`~parkour_torchrl.transforms.disable_noise` leaves on; with a range,
    disabling the noise makes the step the identity.

    Args:
        kernel_size: odd kernel size (default 3).
        sigma: ``(low, high)`` range of the per-image sigma (default (0.1, 2.0)),
            or one fixed sigma; all > 0.
        in_keys: depth entries; defaults to ``["depth"]``.
        out_keys: defaults to ``in_keys``.
        seed: optional generator seed.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> depth = torch.zeros(1, 5, 5)
        >>> depth[0, 2, 2] = 1.0
        >>> out = DepthGaussianBlur(sigma=1.0)(TensorDict(depth=depth))["depth"]
        >>> round(float(out.sum()), 4), round(float(out[0, 2, 2]), 4)
        (1.0, 0.2042)
    """

    def __init__(
        self,
        kernel_size: int = BLUR_KERNEL_SIZE,
        sigma: float | tuple[float, float] = BLUR_SIGMA_RANGE,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        *,
        seed: int | None = None,
    ) -> None:
        kernel_size = _check_int("kernel_size", kernel_size, low=1)
        if kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd, got {kernel_size}")
        self.kernel_size = kernel_size
        if isinstance(sigma, (tuple, list)):
            if len(sigma) != 2:
                raise ValueError(f"sigma must be a number or a (low, high) pair, got {sigma!r}")
            low = _check_number("sigma[0] (low)", sigma[0])
            high = _check_number("sigma[1] (high)", sigma[1])
            if low <= 0 or high < low:
                raise ValueError(f"sigma range must satisfy 0 < low <= high, got {sigma!r}")
            self.sigma_range: tuple[float, float] | None = (low, high)
            self.fixed_sigma: float | None = None
        else:
            value = _check_number("sigma", sigma)
            if value <= 0:
                raise ValueError(f"sigma must be > 0, got {sigma!r}")
            self.sigma_range = None
            self.fixed_sigma = value
        in_keys, out_keys = _keys_or_default(in_keys, out_keys)
        super().__init__(in_keys=in_keys, out_keys=out_keys, seed=seed)

    def _check_image_size(self, height: int, width: int) -> None:
        radius = self.kernel_size // 2
        if radius >= height or radius >= width:
            raise ValueError(
                f"kernel_size={self.kernel_size} is too large for images of {height} x {width} (reflect padding)"
            )

    def _draw_kernels(self, num_images: int, device: torch.device) -> torch.Tensor | None:
        """The float64 kernels of the next ``num_images`` images, or ``None`` if this call blurs nothing.

        Shape ``(num_images, kernel_size)``, or ``(1, kernel_size)`` for a fixed
        sigma. The one place the step draws random numbers, shared with the
        fused blur + resize of :class:`DepthPipeline` so that both paths use the
        same sigmas.
        """
        if self.kernel_size == 1:
            return None
        if self.fixed_sigma is not None:
            sigma = torch.full((1,), self.fixed_sigma, dtype=torch.float64, device=device)
        elif not self.noise_enabled:
            return None
        else:
            low, high = self.sigma_range
            u = torch.rand(num_images, generator=self.generator(device), device=device, dtype=torch.float64)
            sigma = low + (high - low) * u
        return gaussian_kernel_weights(self.kernel_size, sigma)

    def _apply_transform(self, depth: torch.Tensor) -> torch.Tensor:
        _check_image(type(self).__name__, depth)
        if self.kernel_size == 1:
            return depth
        height, width = depth.shape[-2:]
        self._check_image_size(height, width)
        images = depth.reshape(-1, height, width)
        kernels = self._draw_kernels(images.shape[0], depth.device)
        if kernels is None:
            return depth
        # OpenCV builds the kernel in double and rounds it to the image type.
        weights = kernels.to(depth.dtype)[:, :, None, None]
        blurred = self._separable_pass(images, weights, dim=-1)
        blurred = self._separable_pass(blurred, weights, dim=-2)
        return blurred.view(depth.shape)

    def _separable_pass(self, images: torch.Tensor, weights: torch.Tensor, dim: int) -> torch.Tensor:
        # Per-image kernels rule out a single conv2d weight (and a grouped conv with
        # one group per image is slow on CPU), so the kernel is applied as in-place
        # weighted adds of shifted views; taps that fall outside the image are
        # reflected as BORDER_REFLECT_101 (OpenCV's default for GaussianBlur).
        radius = self.kernel_size // 2
        size = images.shape[dim]
        out = images * weights[:, radius]
        for tap in range(1, radius + 1):
            w = weights[:, radius + tap]  # the kernel is symmetric
            out.narrow(dim, tap, size - tap).addcmul_(images.narrow(dim, 0, size - tap), w)
            out.narrow(dim, 0, size - tap).addcmul_(images.narrow(dim, tap, size - tap), w)
            for j in range(tap):
                out.narrow(dim, j, 1).addcmul_(images.narrow(dim, tap - j, 1), w)
                out.narrow(dim, size - 1 - j, 1).addcmul_(images.narrow(dim, size - 1 - tap + j, 1), w)
        return out

    def extra_repr(self) -> str:
        sigma = self.fixed_sigma if self.fixed_sigma is not None else self.sigma_range
        return f"{super().extra_repr()}, kernel_size={self.kernel_size}, sigma={sigma}"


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


class DepthResize(_KeywiseCallMixin, ApplyOnResetMixin, ObservationTransform):
    """Downsamples depth images with OpenCV's ``INTER_AREA`` (pixel-area averaging).

    TorchRL's ``Resize`` needs torchvision and interpolates bilinearly; torch's
    ``interpolate(mode="area")`` is adaptive average pooling, which differs from
    OpenCV's fractional-coverage ``INTER_AREA`` when the scale is not an integer
    (120 x 160 cropped to 104 x 135, to 58 x 87). This step reproduces
    ``cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)`` to float
    tolerance with one matrix product per axis (:func:`area_resize_matrix`).
    Upsampling is not supported.

    Args:
        height: output height (default 58).
        width: output width (default 87).
        in_keys: depth entries; defaults to ``["depth"]``.
        out_keys: defaults to ``in_keys``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> DepthResize()(TensorDict(depth=torch.zeros(2, 1, 104, 135)))["depth"].shape
        torch.Size([2, 1, 58, 87])
    """

    def __init__(
        self,
        height: int = layout.DEPTH_PROCESSED_HW[0],
        width: int = layout.DEPTH_PROCESSED_HW[1],
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        self.height = _check_int("height", height, low=1)
        self.width = _check_int("width", width, low=1)
        in_keys, out_keys = _keys_or_default(in_keys, out_keys)
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        # (in_h, in_w, blur radius, device, dtype) -> banded windows; built on first use.
        self.__dict__["_tables"] = {}

    def _windows(
        self, in_h: int, in_w: int, radius: int, device: torch.device, dtype: torch.dtype
    ) -> tuple[list[_Window], list[_Window]]:
        key = (in_h, in_w, radius, str(device), dtype)
        tables = self.__dict__["_tables"].get(key)
        if tables is None:
            tables = tuple(
                _banded_windows(
                    area_resize_matrix(in_size, out_size) @ _reflect_neighbour_sums(in_size, radius),
                    _WINDOW_OUTPUTS,
                    device,
                    dtype,
                )
                for in_size, out_size in ((in_h, self.height), (in_w, self.width))
            )
            self.__dict__["_tables"][key] = tables
        return tables

    def _resample(self, images: torch.Tensor, kernels: torch.Tensor | None = None) -> torch.Tensor:
        """Area-resizes ``(N, H, W)`` images, optionally blurring each first with its own kernel.

        ``kernels`` (``(N, k)`` or ``(1, k)``, symmetric, as
        :meth:`DepthGaussianBlur._draw_kernels` returns) folds the separable
        blur into the resize: per axis the blur is ``sum_s w_s * N_s`` with
        ``N_s`` the sum of the two reflected shifts by ``s`` pixels, so
        ``resize(blur(X)) = (sum_s wy_s R_y N_s) X (sum_t wx_t R_x N_t)^T``. The
        shared ``R N_s`` are banded; both axes are applied as a few products
        over windows of the band (dense products would be 2-3x the work),
        per image where a kernel is given.
        """
        num_images, in_h, in_w = images.shape
        radius = 0 if kernels is None else kernels.shape[-1] // 2
        rows, cols = self._windows(in_h, in_w, radius, images.device, images.dtype)
        taps = None
        if kernels is not None:
            # Centre tap first, then one side (the kernel is symmetric).
            taps = kernels[:, radius:].to(images.dtype).expand(num_images, radius + 1)
        # Rows first: 104 -> 58 shrinks more than 135 -> 87, so the second
        # product runs on fewer rows.
        parts = [_apply_window(window, images, _window_matrices(window, taps), dim=-2) for window in rows]
        resized_rows = parts[0] if len(parts) == 1 else torch.cat(parts, dim=-2)
        parts = [_apply_window(window, resized_rows, _window_matrices(window, taps), dim=-1) for window in cols]
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)

    def _apply_transform(self, depth: torch.Tensor) -> torch.Tensor:
        _check_image(type(self).__name__, depth)
        in_h, in_w = depth.shape[-2:]
        if self.height > in_h or self.width > in_w:
            raise ValueError(
                f"DepthResize only downsamples: images of {in_h} x {in_w} cannot become "
                f"height={self.height} x width={self.width}"
            )
        if (in_h, in_w) == (self.height, self.width):
            return depth
        resized = self._resample(depth.reshape(-1, in_h, in_w))
        return resized.reshape(*depth.shape[:-2], self.height, self.width)

    def _transform_image_spec(self, spec: TensorSpec) -> TensorSpec:
        return _spec_through(self, spec)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(height={self.height}, width={self.width}, "
            f"in_keys={self.in_keys}, out_keys={self.out_keys})"
        )


class DepthNormalize(ObservationNorm):
    """Maps metric depth in ``[min_depth, max_depth]`` to ``[-0.5, 0.5]``.

    ``(d - (min_depth + max_depth) / 2) / (max_depth - min_depth)``: TorchRL's
    :class:`~torchrl.envs.ObservationNorm` with ``standard_normal=True``, its
    loc and scale taken from the clip bounds, then clamped to [-0.5, 0.5]
    (which only removes float rounding for depth already clipped).

    Args:
        min_depth: near clip in metres (default 0.15).
        max_depth: far clip in metres (default 3.0), > ``min_depth``.
        in_keys: depth entries; defaults to ``["depth"]``.
        out_keys: defaults to ``in_keys``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> DepthNormalize()(TensorDict(depth=torch.tensor([0.15, 1.575, 3.0])))["depth"]
        tensor([-0.5000,  0.0000,  0.5000])
    """

    def __init__(
        self,
        min_depth: float = MIN_DEPTH_M,
        max_depth: float = MAX_DEPTH_M,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        min_depth = _check_number("min_depth", min_depth)
        max_depth = _check_number("max_depth", max_depth)
        if max_depth <= min_depth:
            raise ValueError(f"max_depth must exceed min_depth, got min_depth={min_depth}, max_depth={max_depth}")
        in_keys, out_keys = _keys_or_default(in_keys, out_keys)
        super().__init__(
            loc=(min_depth + max_depth) / 2,
            scale=max_depth - min_depth,
            in_keys=in_keys,
            out_keys=out_keys,
            standard_normal=True,
        )
        self.min_depth = min_depth
        self.max_depth = max_depth

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        # ObservationNorm's generic affine takes four full passes; with loc and scale
        # fixed this is one out-of-place op and two in-place ones. Blur and area
        # weights sum to 1 only up to float rounding, so a patch at the far clip can
        # land one ulp past 0.5: the clamp keeps the range exact.
        loc = self.loc.to(device=obs.device, dtype=obs.dtype)
        scale = self.scale.to(device=obs.device, dtype=obs.dtype)
        return torch.sub(obs, loc).div_(scale).clamp_(-0.5, 0.5)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        # The clamp makes the output range exact, whatever the input spec.
        keys = set(observation_spec.keys(True, True))
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            if in_key not in keys:
                raise KeyError(f"{type(self).__name__}: in_key {in_key!r} is not in the observation spec")
            spec = observation_spec[in_key]
            observation_spec[out_key] = Bounded(-0.5, 0.5, shape=spec.shape, dtype=spec.dtype, device=spec.device)
        return observation_spec


class DepthPipeline(Compose):
    """A ``Compose`` of depth steps that runs two sequences of them fused.

    It holds, iterates and applies exactly the steps it is given (so each step
    can still be taken out and used alone, and iterating over it runs them one
    by one), except for two patterns, on the same keys:

    - ``ClipTransform``, :class:`DepthContourArtifacts`, :class:`DepthCrop`:
      only the pixels the crop keeps are clipped (plus a one-pixel margin in
      the images that get contours), into a contiguous image. Exactly the
      steps' result, at about a third of their CPU time.
    - :class:`DepthGaussianBlur`, :class:`DepthResize`: the resize applies
      the blur folded into its matrices (:meth:`DepthResize._resample`), with
      the sigmas drawn from the blur's generator as the blur would draw them;
      equal to the two steps up to float rounding (~1e-7), at under half their
      CPU time, and the full-resolution blurred image is never written.

    The random streams advance exactly as when the steps run one by one, so a
    seeded pipeline gives the same artifacts either way.

    Args:
        *transforms: the steps, in order.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> steps = [DepthGaussianBlur(sigma=1.0), DepthResize(29, 40)]
        >>> fused = DepthPipeline(*steps)(TensorDict(depth=torch.rand(2, 1, 60, 80)))
        >>> fused["depth"].shape
        torch.Size([2, 1, 29, 40])
    """

    def _run(self, tensordict: TensorDictBase, apply_step, missing_ok: bool = False) -> TensorDictBase:
        steps = list(self.transforms)
        index = 0
        while index < len(steps):
            step = steps[index]
            following = steps[index + 1] if index + 1 < len(steps) else None
            if _clip_contour_crop_fusable(steps, index):
                tensordict = _clip_contour_crop(*steps[index : index + 3], tensordict, missing_ok)
                index += 3
            elif _blur_resize_fusable(step, following):
                tensordict = _blur_then_resize(step, following, tensordict, missing_ok)
                index += 2
            else:
                tensordict = apply_step(step, tensordict)
                index += 1
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._run(next_tensordict, lambda step, td: step._call(td))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._run(tensordict, lambda step, td: step(td))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._run(next_tensordict, lambda step, td: step._step(tensordict, td))

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # The steps' own _reset tolerates missing keys (ApplyOnResetMixin): so does the fused pair.
        return self._run(tensordict_reset, lambda step, td: step._reset(tensordict, td), missing_ok=True)

    def clone(self) -> DepthPipeline:
        return DepthPipeline(*(step.clone() for step in self.transforms))


def _clip_contour_crop_fusable(steps: list, index: int) -> bool:
    if index + 2 >= len(steps):
        return False
    clip, contour, crop = steps[index : index + 3]
    keys = list(clip.out_keys)
    return (
        type(clip) is ClipTransform
        and type(contour) is DepthContourArtifacts
        and type(crop) is DepthCrop
        and list(contour.in_keys) == list(contour.out_keys) == list(crop.in_keys) == list(crop.out_keys) == keys
        and len(set(map(str, keys))) == len(keys)
    )


def _clip_bounds(clip: ClipTransform, device: torch.device):
    # ClipTransform keeps its bounds as 0-d tensors, and a tensor clamp is ~3x slower
    # than a scalar one on CPU; on an accelerator .item() would sync, so keep tensors.
    bounds = (clip.low, clip.high)
    if device.type == "cpu":
        return tuple(None if b is None else b.item() for b in bounds)
    return tuple(None if b is None else b.to(device) for b in bounds)


def _clip_contour_crop(
    clip: ClipTransform,
    contour: DepthContourArtifacts,
    crop: DepthCrop,
    tensordict: TensorDictBase,
    missing_ok: bool,
) -> TensorDictBase:
    """Clip, contour artifacts and crop, computing only what the crop keeps.

    Clipping is pointwise and a contour pixel depends only on its four
    neighbours, so clipping the cropped window (plus a one-pixel margin in
    the images that get contours) gives exactly the steps' result while
    reading a quarter fewer pixels and writing no full-size image.
    """
    for in_key, out_key in zip(clip.in_keys, clip.out_keys):
        depth = tensordict.get(in_key, None)
        if depth is None:
            if missing_ok or clip.missing_tolerance:
                continue
            raise KeyError(f"{clip}: {in_key!r} not found in {tensordict}")
        _check_image(type(contour).__name__, depth)
        height, width = depth.shape[-2:]
        cropped = crop._apply_transform(depth)  # a view; checks the margins
        low, high = _clip_bounds(clip, depth.device)
        processed = cropped.clamp(low, high).contiguous()
        images = depth.reshape(-1, height, width)
        index = contour._choose_images(images.shape[0], depth.device)
        if index is not None:
            # The crop window grown by the one pixel the gradient looks at, within the image.
            top, left = max(crop.top - 1, 0), max(crop.left - 1, 0)
            bottom, right = min(height - crop.bottom + 1, height), min(width - crop.right + 1, width)
            window = images[:, top:bottom, left:right].index_select(0, index).clamp_(low, high)
            weights = contour._edge_weights(window)
            rows = slice(crop.top - top, crop.top - top + cropped.shape[-2])
            cols = slice(crop.left - left, crop.left - left + cropped.shape[-1])
            painted = contour._paint(window[:, rows, cols], weights[:, rows, cols])
            processed.view(-1, *cropped.shape[-2:]).index_copy_(0, index, painted)
        tensordict.set(out_key, processed)
    return tensordict


def _blur_resize_fusable(step, following) -> bool:
    return (
        type(step) is DepthGaussianBlur
        and type(following) is DepthResize
        and list(step.in_keys) == list(step.out_keys) == list(following.in_keys) == list(following.out_keys)
    )


def _blur_then_resize(
    blur: DepthGaussianBlur, resize: DepthResize, tensordict: TensorDictBase, missing_ok: bool
) -> TensorDictBase:
    for key in blur.in_keys:
        depth = tensordict.get(key, None)
        if depth is None:
            if missing_ok or blur.missing_tolerance:
                continue
            raise KeyError(f"{blur}: {key!r} not found in {tensordict}")
        # The checks and the random draws of the two steps, in their order.
        _check_image(type(blur).__name__, depth)
        in_h, in_w = depth.shape[-2:]
        if blur.kernel_size > 1:
            blur._check_image_size(in_h, in_w)
        images = depth.reshape(-1, in_h, in_w)
        kernels = blur._draw_kernels(images.shape[0], depth.device)
        _check_image(type(resize).__name__, depth)
        if resize.height > in_h or resize.width > in_w:
            # Let the resize raise its own error.
            resize._apply_transform(depth)
        resized = resize._resample(images, kernels)
        tensordict.set(key, resized.reshape(*depth.shape[:-2], resize.height, resize.width))
    return tensordict


@dataclasses.dataclass(frozen=True)
class DepthPipelineConfig:
    """Every figure of the depth pipeline; defaults are the paper's.

    Field names are the keyword overrides of :func:`make_depth_pipeline`.
    ``artifact_fill`` and ``contour_fill`` default to ``max_depth``;
    ``deploy_blur_sigma`` (the fixed sigma used in deploy mode, which the paper
    does not give) defaults to the middle of ``blur_sigma_range``; set it to 0 to
    skip the blur on the robot.

    Examples:
        >>> DepthPipelineConfig().crop
        (20, 5, 0, 16)
        >>> DepthPipelineConfig(max_depth=2.0).resolved_artifact_fill
        2.0
    """

    min_depth: float = MIN_DEPTH_M
    max_depth: float = MAX_DEPTH_M
    contour_threshold: float = CONTOUR_THRESHOLD
    contour_prob: float = CONTOUR_PROB
    contour_fill: float | None = None
    crop_left: int = CROP_LEFT
    crop_right: int = CROP_RIGHT
    crop_top: int = CROP_TOP
    crop_bottom: int = CROP_BOTTOM
    artifact_prob: float = ARTIFACT_PROB
    artifact_height_mean_std: tuple[float, float] = ARTIFACT_HEIGHT_MEAN_STD
    artifact_width_mean_std: tuple[float, float] = ARTIFACT_WIDTH_MEAN_STD
    artifact_fill: float | None = None
    blur_kernel_size: int = BLUR_KERNEL_SIZE
    blur_sigma_range: tuple[float, float] = BLUR_SIGMA_RANGE
    deploy_blur_sigma: float | None = None
    out_height: int = layout.DEPTH_PROCESSED_HW[0]
    out_width: int = layout.DEPTH_PROCESSED_HW[1]

    def __post_init__(self) -> None:
        _check_number("min_depth", self.min_depth)
        _check_number("max_depth", self.max_depth)
        if self.max_depth <= self.min_depth:
            raise ValueError(
                f"max_depth must exceed min_depth, got min_depth={self.min_depth}, max_depth={self.max_depth}"
            )
        if self.deploy_blur_sigma is not None:
            _check_number("deploy_blur_sigma", self.deploy_blur_sigma, low=0.0)

    @property
    def crop(self) -> tuple[int, int, int, int]:
        """(left, right, top, bottom)."""
        return (self.crop_left, self.crop_right, self.crop_top, self.crop_bottom)

    @property
    def resolved_contour_fill(self) -> float:
        return self.max_depth if self.contour_fill is None else self.contour_fill

    @property
    def resolved_artifact_fill(self) -> float:
        return self.max_depth if self.artifact_fill is None else self.artifact_fill

    @property
    def resolved_deploy_blur_sigma(self) -> float:
        if self.deploy_blur_sigma is None:
            return sum(self.blur_sigma_range) / 2
        return self.deploy_blur_sigma


def make_depth_pipeline(
    mode: Literal["train", "deploy"] = "train",
    in_keys: Sequence[NestedKey] = (layout.DEPTH_KEY,),
    out_keys: Sequence[NestedKey] | None = None,
    *,
    seed: int | None = None,
    **overrides,
) -> Compose:
    """The paper's depth pipeline as a TorchRL ``Compose`` (a :class:`DepthPipeline`).

    Train mode: clip, contour artifacts, crop, rectangle artifacts, random blur,
    resize, normalise. Deploy mode: clip, crop, blur with the fixed
    ``deploy_blur_sigma``, resize, normalise (fully deterministic). Under
    :func:`~parkour_torchrl.transforms.disable_noise` a train pipeline reduces to
    clip, crop, resize, normalise.

    Args:
        mode: ``"train"`` or ``"deploy"``.
        in_keys: the metric-depth entries, shape ``(..., 1, 120, 160)`` for the
            env's camera (any ``(..., H, W)`` works).
        out_keys: where to write the processed images; defaults to ``in_keys``.
            With different keys the raw depth stays untouched.
        seed: optional seed; each stochastic step gets its own derived seed.
        **overrides: any field of :class:`DepthPipelineConfig`.

    Raises:
        ValueError: unknown mode or override name, or an invalid figure.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> pipeline = make_depth_pipeline("train", seed=0)
        >>> out = pipeline(TensorDict(depth=3 * torch.rand(4, 1, 120, 160), batch_size=[4]))
        >>> out["depth"].shape, bool(out["depth"].abs().max() <= 0.5)
        (torch.Size([4, 1, 58, 87]), True)
    """
    if mode not in ("train", "deploy"):
        raise ValueError(f"mode must be 'train' or 'deploy', got {mode!r}")
    allowed = {f.name for f in dataclasses.fields(DepthPipelineConfig)}
    unknown = sorted(set(overrides) - allowed)
    if unknown:
        raise ValueError(f"unknown depth pipeline overrides {unknown}; allowed: {sorted(allowed)}")
    config = DepthPipelineConfig(**overrides)
    # As everywhere in TorchRL, a str or a tuple is one (nested) key; a list holds several.
    in_keys = [in_keys] if isinstance(in_keys, (str, tuple)) else list(in_keys)
    if out_keys is None:
        out_keys = in_keys
    else:
        out_keys = [out_keys] if isinstance(out_keys, (str, tuple)) else list(out_keys)
    if len(out_keys) != len(in_keys):
        raise ValueError(f"out_keys must have one entry per in_key; got {in_keys} and {out_keys}")
    # The first step moves the data to out_keys; every later step works in place there.
    keys = dict(in_keys=out_keys, out_keys=out_keys)
    steps: list = [ClipTransform(in_keys=in_keys, out_keys=out_keys, low=config.min_depth, high=config.max_depth)]
    if mode == "train":
        # The clip always returns a fresh tensor, so the artifact steps may write in place.
        steps.append(
            DepthContourArtifacts(
                config.contour_threshold, config.contour_prob, config.resolved_contour_fill, **keys, inplace=True
            )
        )
    steps.append(DepthCrop(*config.crop, **keys))
    if mode == "train":
        steps.append(
            DepthRectangleArtifacts(
                config.artifact_prob,
                config.artifact_height_mean_std,
                config.artifact_width_mean_std,
                config.resolved_artifact_fill,
                **keys,
                inplace=True,
            )
        )
    if mode == "train":
        sigma = config.blur_sigma_range
    else:
        sigma = config.resolved_deploy_blur_sigma if config.resolved_deploy_blur_sigma > 0 else None
    if sigma is not None:
        steps.append(DepthGaussianBlur(config.blur_kernel_size, sigma, **keys))
    steps.append(DepthResize(config.out_height, config.out_width, **keys))
    steps.append(DepthNormalize(config.min_depth, config.max_depth, **keys))
    pipeline = DepthPipeline(*steps)
    if seed is not None:
        set_noise_seed(pipeline, seed)
    return pipeline


def process_depth_frame(frame: np.ndarray, config: DepthPipelineConfig | None = None) -> np.ndarray:
    """Deploy-mode pipeline on one raw camera frame, with numpy and OpenCV.

    Clip, crop, ``cv2.GaussianBlur`` with the fixed deploy sigma,
    ``cv2.resize(..., INTER_AREA)``, normalise: the same figures and the same
    result (to float tolerance) as ``make_depth_pipeline("deploy")``.

    Args:
        frame: metric depth in metres, shape ``(H, W)``, any real dtype.
        config: pipeline figures; the paper's by default.

    Returns:
        float32 array of shape ``(out_height, out_width)`` in [-0.5, 0.5].

    Examples:
        >>> import numpy as np
        >>> process_depth_frame(np.full((120, 160), 1.575)).shape
        (58, 87)
    """
    import cv2

    config = DepthPipelineConfig() if config is None else config
    frame = np.asarray(frame)
    if frame.ndim != 2:
        raise ValueError(f"frame must be a 2-D (H, W) depth image, got shape {frame.shape}")
    height, width = frame.shape
    left, right, top, bottom = config.crop
    if top + bottom >= height or left + right >= width:
        raise ValueError(f"crop {config.crop} (left, right, top, bottom) leaves no pixel of a {height} x {width} frame")
    depth = np.clip(frame.astype(np.float32), config.min_depth, config.max_depth)
    depth = np.ascontiguousarray(depth[top : height - bottom, left : width - right])
    sigma = config.resolved_deploy_blur_sigma
    if sigma > 0 and config.blur_kernel_size > 1:
        k = config.blur_kernel_size
        depth = cv2.GaussianBlur(depth, (k, k), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT_101)
    depth = cv2.resize(depth, (config.out_width, config.out_height), interpolation=cv2.INTER_AREA)
    mid = (config.min_depth + config.max_depth) / 2
    return ((depth - np.float32(mid)) / np.float32(config.max_depth - config.min_depth)).astype(np.float32)
