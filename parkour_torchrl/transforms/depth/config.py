"""Every figure of the depth pipeline, and the config that gathers them.

The paper's figures (Sec. "Depth Image Pipeline", Fig. 3, Table II) as module constants,
the defaults of every step; :class:`DepthPipelineConfig` holds one set of them for
:func:`~parkour_torchrl.transforms.make_depth_pipeline` and
:func:`~parkour_torchrl.transforms.process_depth_frame`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from parkour_torchrl import layout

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
    "DepthPipelineConfig",
    "MAX_DEPTH_M",
    "MIN_DEPTH_M",
]

# Paper figures of the depth pipeline (Sec. "Depth Image Pipeline", Fig. 3, Table II).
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
