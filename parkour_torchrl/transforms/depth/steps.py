"""The image steps of the pipeline: crop, Gaussian blur, area resize and normalisation."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite, TensorSpec
from torchrl.envs.transforms import ObservationNorm, ObservationTransform

from parkour_torchrl import layout
from parkour_torchrl.transforms.depth._common import _check_image, _keys_or_default, _KeywiseCallMixin, _spec_through
from parkour_torchrl.transforms.depth.config import (
    BLUR_KERNEL_SIZE,
    BLUR_SIGMA_RANGE,
    CROP_BOTTOM,
    CROP_LEFT,
    CROP_RIGHT,
    CROP_TOP,
    MAX_DEPTH_M,
    MIN_DEPTH_M,
    _check_int,
    _check_number,
)
from parkour_torchrl.transforms.depth.resampling import (
    _WINDOW_OUTPUTS,
    _apply_window,
    _banded_windows,
    _reflect_neighbour_sums,
    _Window,
    _window_matrices,
    area_resize_matrix,
    gaussian_kernel_weights,
)
from parkour_torchrl.transforms.stochastic import ApplyOnResetMixin, StochasticTransform

__all__ = ["DepthCrop", "DepthGaussianBlur", "DepthNormalize", "DepthResize"]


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
