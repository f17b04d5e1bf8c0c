"""A video of one env's episode from a chase camera, with the depth image and the MoE gates beside it.

:class:`ChaseVideo` is an ``observer`` of :func:`~parkour_torchrl.eval.evaluate_locomotion`
(or :func:`~parkour_torchrl.eval.run_box_benchmark`): after every policy step it renders
env ``env_index`` with the env's own chase camera (:class:`~parkour_torchrl.envs.render.ChaseCamera`,
what ``ParkourEnv.render`` draws) and, beside the frame, when the step's tensordict holds
them, the depth image the policy saw (``"depth"``) and the MoE's gates (``("moe",
"gates")``) as bars. The frames go to an MP4 written with OpenCV or, given a TorchRL
``logger``, through TorchRL's :class:`~torchrl.record.VideoRecorder` to that logger
(CSV, TensorBoard, W&B: the logger's own video format).

The panels are why this is an observer and not only TorchRL's recorder on the env
(``TransformedEnv(env, Compose(PixelRenderTransform(), VideoRecorder(logger)))``, which
``ParkourEnv.render`` supports for the bare frame): the depth and the gates are the
policy's, in the step's tensordict, which an env transform does not see.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from parkour_torchrl.envs.render import ChaseCamera
from parkour_torchrl.errors import ConfigError

__all__ = ["ChaseVideo"]

_DEPTH_KEY = "depth"
_GATES_KEY = ("moe", "gates")


class ChaseVideo:
    """Renders one env after every policy step of its first episode into an MP4 (OpenCV's ``mp4v``) or a TorchRL logger.

    Use as a context manager (or call :meth:`close`). The clip ends with the env's
    episode (a fall, the last goal, the time limit): the step that ends it is its last frame.

    Args:
        path: the ``.mp4`` to write.
        env_index: the env to film.
        width, height: the camera frame in pixels (panels are added to its right).
        fps: frames per second of the file; ``None``: real time (one frame per policy step).
        every: render every this many policy steps.
        distance, azimuth, elevation: the chase camera: metres from the base, degrees
            around it (MuJoCo's convention: 0 looks along +x, the way the courses run),
            degrees above it (negative: looking down).
        panels: draw the depth image and the MoE gates beside the frame when present.
        logger: a TorchRL logger: the frames go through TorchRL's ``VideoRecorder`` to
            its ``log_video`` under ``tag`` on :meth:`close` (``path`` is then unused:
            the logger decides where; e.g. ``CSVLogger(..., video_format="pt")``).
            ``None``: an MP4 at ``path``.
        tag: the video's name in the logger.

    Attributes:
        frames: frames written so far.

    Examples:
        >>> import os, tempfile
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from parkour_torchrl.eval import evaluate_locomotion, zero_action_policy
        >>> flat = {"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]}
        >>> path = os.path.join(tempfile.mkdtemp(), "clip.mp4")
        >>> with ChaseVideo(path, width=64, height=48) as video:
        ...     _ = evaluate_locomotion(lambda: ParkourEnv(1, terrain=flat, num_threads=1, seed=0),
        ...                             zero_action_policy(), seconds=0.1, observer=video)
        >>> video.frames
        5
    """

    def __init__(self, path: str | Path, *, env_index: int = 0, width: int = 480, height: int = 360,
                 fps: float | None = None, every: int = 1, distance: float = 2.0, azimuth: float = 20.0,
                 elevation: float = -20.0, panels: bool = True, logger: Any = None, tag: str = "chase"):
        for name, value in (("width", width), ("height", height), ("every", every)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"video {name} must be an integer >= 1, got {value!r}")
        if isinstance(env_index, bool) or not isinstance(env_index, int) or env_index < 0:
            raise ConfigError(f"video env_index must be an integer >= 0, got {env_index!r}")
        if fps is not None and not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
            raise ConfigError(f"video fps must be a number > 0 or None, got {fps!r}")
        self.path = Path(path)
        self.env_index, self.width, self.height, self.every = env_index, width, height, every
        self.fps, self.panels = fps, panels
        self.chase = ChaseCamera(width, height, distance=distance, azimuth=azimuth, elevation=elevation)
        self.frames = 0
        self._opened = False
        self._writer: Any = None
        self._recorder: Any = None
        if logger is not None:
            from torchrl.record import VideoRecorder

            self._recorder = VideoRecorder(logger, tag=tag, in_keys=["pixels"])

    def __enter__(self) -> "ChaseVideo":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _open(self, env: Any) -> None:
        if self.env_index >= env.num_envs:
            raise ConfigError(f"video env_index must be below the env's num_envs {env.num_envs}, got {self.env_index}")
        self._fps = self.fps if self.fps is not None else 1.0 / (float(env.dt) * self.every)
        self._opened = True

    def __call__(self, step: Any) -> None:
        """Renders ``step`` (an :class:`~parkour_torchrl.eval.rollout.EvalStep`) if it is due."""
        from parkour_torchrl.eval.rollout import parkour_base_env

        if step.step % self.every or not bool(step.active[self.env_index]):
            return  # not due, or the env's episode has ended (its trial is over)
        env = parkour_base_env(step.env)  # the frame is a render of its simulation
        if not self._opened:
            self._open(env)
        i = self.env_index
        frame = self.chase.frame(env, i)  # (height, width, 3) RGB uint8
        if self.panels:
            frame = np.concatenate([frame] + self._panels(step.td, i), axis=1)
        self._write(frame)

    def _panels(self, td: Any, i: int) -> list[np.ndarray]:
        import cv2

        panels = []
        depth = td.get(_DEPTH_KEY, None)
        if depth is not None:
            image = depth[i].detach().float().cpu().reshape(depth.shape[-2], depth.shape[-1]).numpy()
            low, high = float(image.min()), float(image.max())
            gray = ((image - low) / (high - low if high > low else 1.0) * 255).astype(np.uint8)
            side = self.height * image.shape[1] // image.shape[0]
            gray = cv2.resize(gray, (side, self.height), interpolation=cv2.INTER_NEAREST)
            panels.append(np.repeat(gray[..., None], 3, axis=2))
        gates = td.get(_GATES_KEY, None)
        if gates is not None:
            panels.append(self._gate_bars(gates[i].detach().float().cpu()))
        return panels

    def _gate_bars(self, gates: torch.Tensor) -> np.ndarray:
        import cv2

        count = gates.numel()
        width = max(count * 8, self.height // 2)
        panel = np.full((self.height, width, 3), 255, dtype=np.uint8)
        bar = width / count
        for e, g in enumerate(gates.clamp(0, 1).tolist()):  # gates sum to 1 over the top-k experts
            top = int(round((self.height - 1) * (1 - g)))
            cv2.rectangle(panel, (int(e * bar) + 1, top), (int((e + 1) * bar) - 2, self.height - 1),
                          (31, 119, 180) if g > 0 else (200, 200, 200), thickness=-1)
        return panel

    def _write(self, frame: np.ndarray) -> None:
        import cv2

        if self._recorder is not None:
            if self.frames and frame.shape != self._shape:  # a panel appeared or went: keep the video's size
                frame = cv2.resize(frame, self._shape[1::-1])
            self._shape = frame.shape
            from tensordict import TensorDict

            self._recorder(TensorDict(pixels=torch.from_numpy(np.ascontiguousarray(frame))))
            self.frames += 1
            return
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            h, w = frame.shape[:2]
            self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self._fps, (w, h))
            if not self._writer.isOpened():
                raise RuntimeError(f"OpenCV could not open {self.path} for writing (mp4v)")
            self._size = (w, h)
        if frame.shape[1::-1] != self._size:  # a panel appeared or went: keep the file's size
            frame = cv2.resize(frame, self._size)
        self._writer.write(np.ascontiguousarray(frame[..., ::-1]))  # OpenCV writes BGR
        self.frames += 1

    def close(self) -> None:
        """Finishes the file (or hands the frames to the logger) and frees the renderer (called by ``with``)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._recorder is not None and self._recorder.obs:
            self._recorder.dump()
        self.chase.close()
