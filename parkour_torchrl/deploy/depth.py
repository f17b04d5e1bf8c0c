"""The robot side of the depth input: raw numpy frames to the artifact's processed image, at the env's rate and lag.

The processing itself is the library's deploy-mode pipeline on numpy frames
(:func:`parkour_torchrl.transforms.depth.process_depth_frame`: clip, crop, OpenCV blur
and ``INTER_AREA`` resize, normalise), which equals ``make_depth_pipeline("deploy")``;
:class:`DeployDepth` only adds the camera's units and the batch and channel
dimensions the policy takes. :class:`DepthFrameSchedule` reproduces when the env's
camera captures and which capture the policy is shown (every
``update_interval`` policy steps, one capture of lag: EP's depth buffer).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from parkour_torchrl.transforms.depth import DepthPipelineConfig, process_depth_frame

__all__ = ["DeployDepth", "DepthFrameSchedule"]


class DeployDepth:
    """Raw depth frames (H, W) to the policy's ``depth`` input (1, 1, 58, 87), float32 in [-0.5, 0.5].

    Args:
        depth_scale: metres per raw unit (1.0 for metres; 0.001 for a RealSense's
            uint16 millimetres).
        config: the pipeline's figures (the paper's by default), as trained.

    Examples:
        >>> import numpy as np
        >>> depth = DeployDepth(depth_scale=0.001)
        >>> image = depth(np.full((120, 160), 1575, dtype=np.uint16))  # 1.575 m: the middle of [0.15, 3]
        >>> image.shape, float(image.abs().max()) < 1e-6
        (torch.Size([1, 1, 58, 87]), True)
    """

    def __init__(self, depth_scale: float = 1.0, config: DepthPipelineConfig | None = None) -> None:
        if not (np.isfinite(depth_scale) and depth_scale > 0):
            raise ValueError(f"depth_scale must be a finite number > 0 (metres per raw unit), got {depth_scale!r}")
        self.depth_scale = float(depth_scale)
        self.config = DepthPipelineConfig() if config is None else config

    def __call__(self, frame: np.ndarray) -> torch.Tensor:
        metres = np.asarray(frame, dtype=np.float32)
        if self.depth_scale != 1.0:
            metres = metres * np.float32(self.depth_scale)
        # a pixel the camera could not measure (NaN, inf) reads as far, as the env's misses do
        metres = np.nan_to_num(metres, nan=self.config.max_depth, posinf=self.config.max_depth,
                               neginf=self.config.max_depth)
        return torch.from_numpy(process_depth_frame(metres, self.config))[None, None]


class DepthFrameSchedule:
    """Which processed frame the policy sees at each policy step, as ``ParkourEnv(depth_camera=...)`` shows it.

    At an episode's start the first capture is shown at once. After policy step ``t``
    (1, 2, ...) with ``t % update_interval == 0`` a new capture is taken and the
    previous one is shown until the next capture (one capture of lag).

    Args:
        capture: returns the processed image of the current state.
        update_interval: policy steps between captures (the camera config's, 5: 10 Hz).

    Examples:
        >>> frames = iter(range(100))
        >>> schedule = DepthFrameSchedule(lambda: next(frames), update_interval=5)
        >>> schedule.reset()
        0
        >>> [schedule.step(t) for t in range(1, 12)]
        [0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1]
    """

    def __init__(self, capture: Callable[[], torch.Tensor], update_interval: int = 5) -> None:
        if isinstance(update_interval, bool) or not isinstance(update_interval, int) or update_interval < 1:
            raise ValueError(f"update_interval must be an integer >= 1, got {update_interval!r}")
        self.capture = capture
        self.update_interval = update_interval
        self._shown = self._last = None

    def reset(self) -> torch.Tensor:
        """Capture the episode's first frame; it is both shown and the latest capture."""
        self._shown = self._last = self.capture()
        return self._shown

    def step(self, step: int) -> torch.Tensor:
        """The frame shown after policy step ``step`` of the episode (counted from 1)."""
        if self._shown is None:
            raise RuntimeError("DepthFrameSchedule.step before reset")
        if step % self.update_interval == 0:
            self._shown, self._last = self._last, self.capture()
        return self._shown
