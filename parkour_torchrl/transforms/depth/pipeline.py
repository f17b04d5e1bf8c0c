"""The composed pipeline: :func:`make_depth_pipeline` and the fused :class:`DepthPipeline`."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms import ClipTransform, Compose

from parkour_torchrl import layout
from parkour_torchrl.transforms.depth._common import _check_image
from parkour_torchrl.transforms.depth.artifacts import DepthContourArtifacts, DepthRectangleArtifacts
from parkour_torchrl.transforms.depth.config import DepthPipelineConfig
from parkour_torchrl.transforms.depth.steps import DepthCrop, DepthGaussianBlur, DepthNormalize, DepthResize
from parkour_torchrl.transforms.stochastic import set_noise_seed

__all__ = ["DepthClip", "DepthPipeline", "make_depth_pipeline"]


class DepthClip(ClipTransform):
    """TorchRL's ``ClipTransform`` to ``[low, high]`` m that reads a pixel without a measurement as far.

    A NaN or infinite pixel (a camera's miss) becomes ``high``, the rule of the
    deployed pipeline (:class:`~parkour_torchrl.deploy.DeployDepth`) and of the env's
    renderer; a plain clamp would pass NaN on into the student's encoder and its loss.

    Examples:
        >>> clip = DepthClip(in_keys=["depth"], low=0.15, high=3.0)
        >>> clip._apply_transform(torch.tensor([float("nan"), float("-inf"), 0.0, 1.0])).tolist()
        [3.0, 3.0, 0.15000000596046448, 1.0]
    """

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return super()._apply_transform(_unmeasured_as_far(obs, self.high))


def _unmeasured_as_far(depth: torch.Tensor, far) -> torch.Tensor:
    # torch.where with the bound as a tensor: no host read of it on an accelerator
    far = torch.as_tensor(far, dtype=depth.dtype, device=depth.device)
    return torch.where(torch.isfinite(depth), depth, far)


class DepthPipeline(Compose):
    """A ``Compose`` of depth steps that runs two sequences of them fused.

    It holds, iterates and applies exactly the steps it is given (so each step
    can still be taken out and used alone, and iterating over it runs them one
    by one), except for two patterns, on the same keys:

    - :class:`DepthClip`, :class:`DepthContourArtifacts`, :class:`DepthCrop`:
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
        type(clip) is DepthClip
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
        processed = _unmeasured_as_far(cropped, high).clamp(low, high).contiguous()
        images = depth.reshape(-1, height, width)
        index = contour._choose_images(images.shape[0], depth.device)
        if index is not None:
            # The crop window grown by the one pixel the gradient looks at, within the image.
            top, left = max(crop.top - 1, 0), max(crop.left - 1, 0)
            bottom, right = min(height - crop.bottom + 1, height), min(width - crop.right + 1, width)
            window = _unmeasured_as_far(images[:, top:bottom, left:right].index_select(0, index), high).clamp_(low, high)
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
    steps: list = [DepthClip(in_keys=in_keys, out_keys=out_keys, low=config.min_depth, high=config.max_depth)]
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
