"""The deploy pipeline on the robot: one numpy frame through OpenCV, no torch."""

from __future__ import annotations

import numpy as np

from parkour_torchrl.transforms.depth.config import DepthPipelineConfig

__all__ = ["process_depth_frame"]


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
    # a pixel without a measurement (NaN, inf) reads as far, as in the env's pipeline (DepthClip)
    far = config.max_depth
    depth = np.clip(np.nan_to_num(frame.astype(np.float32), nan=far, posinf=far, neginf=far), config.min_depth, far)
    depth = np.ascontiguousarray(depth[top : height - bottom, left : width - right])
    sigma = config.resolved_deploy_blur_sigma
    if sigma > 0 and config.blur_kernel_size > 1:
        k = config.blur_kernel_size
        depth = cv2.GaussianBlur(depth, (k, k), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT_101)
    depth = cv2.resize(depth, (config.out_width, config.out_height), interpolation=cv2.INTER_AREA)
    mid = (config.min_depth + config.max_depth) / 2
    return ((depth - np.float32(mid)) / np.float32(config.max_depth - config.min_depth)).astype(np.float32)
