"""The depth image pipeline of the paper (Sec. "Depth Image Pipeline", Fig. 3).

Metric depth of shape ``(..., H, W)`` (the env writes ``(..., 1, 120, 160)``)
goes through, in order:

1. clip to [0.15, 3.0] m (:class:`DepthClip`, TorchRL's ``ClipTransform`` that reads a NaN or infinite pixel as far);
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

The package, by concern: :mod:`~parkour_torchrl.transforms.depth.config` (the paper's
figures, :class:`DepthPipelineConfig`), :mod:`~parkour_torchrl.transforms.depth.artifacts`
(steps 2 and 4), :mod:`~parkour_torchrl.transforms.depth.steps` (crop, blur, resize,
normalise), :mod:`~parkour_torchrl.transforms.depth.resampling` (the OpenCV-equal kernel
and area-resize maths), :mod:`~parkour_torchrl.transforms.depth.pipeline` (the fused
``Compose`` and its factory) and :mod:`~parkour_torchrl.transforms.depth.deploy` (the
numpy/OpenCV frame path). Everything public is importable from here.
"""

from parkour_torchrl.transforms.depth.artifacts import DepthContourArtifacts, DepthRectangleArtifacts
from parkour_torchrl.transforms.depth.config import (
    ARTIFACT_HEIGHT_MEAN_STD,
    ARTIFACT_PROB,
    ARTIFACT_WIDTH_MEAN_STD,
    BLUR_KERNEL_SIZE,
    BLUR_SIGMA_RANGE,
    CONTOUR_PROB,
    CONTOUR_THRESHOLD,
    CROP_BOTTOM,
    CROP_LEFT,
    CROP_RIGHT,
    CROP_TOP,
    MAX_DEPTH_M,
    MIN_DEPTH_M,
    DepthPipelineConfig,
)
from parkour_torchrl.transforms.depth.deploy import process_depth_frame
from parkour_torchrl.transforms.depth.pipeline import DepthClip, DepthPipeline, make_depth_pipeline
from parkour_torchrl.transforms.depth.resampling import gaussian_kernel_weights
from parkour_torchrl.transforms.depth.steps import DepthCrop, DepthGaussianBlur, DepthNormalize, DepthResize

__all__ = [
    "ARTIFACT_HEIGHT_MEAN_STD",
    "ARTIFACT_PROB",
    "ARTIFACT_WIDTH_MEAN_STD",
    "BLUR_KERNEL_SIZE",
    "BLUR_SIGMA_RANGE",
    "CONTOUR_PROB",
    "CONTOUR_THRESHOLD",
    "CROP_BOTTOM",
    "CROP_LEFT",
    "CROP_RIGHT",
    "CROP_TOP",
    "DepthClip",
    "DepthContourArtifacts",
    "DepthCrop",
    "DepthGaussianBlur",
    "DepthNormalize",
    "DepthPipeline",
    "DepthPipelineConfig",
    "DepthRectangleArtifacts",
    "DepthResize",
    "MAX_DEPTH_M",
    "MIN_DEPTH_M",
    "gaussian_kernel_weights",
    "make_depth_pipeline",
    "process_depth_frame",
]
