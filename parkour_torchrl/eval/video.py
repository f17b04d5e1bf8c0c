"""An MP4 of one env's episode from a chase camera, with the depth image and the MoE gates beside it.

:class:`ChaseVideo` is an ``observer`` of :func:`~parkour_torchrl.eval.evaluate_locomotion`
(or :func:`~parkour_torchrl.eval.run_box_benchmark`): after every policy step it renders
env ``env_index`` with MuJoCo's :class:`mujoco.Renderer` (offscreen; ``MUJOCO_GL=egl``
on a machine without a display) on that env's own model (``SimBackend.env_model``: its
tile, its randomised physics), from a camera that follows the base, and writes the frame
with OpenCV. Beside the frame it draws, when the step's tensordict holds them, the depth
image the policy saw (``"depth"``) and the MoE's gates (``("moe", "gates")``) as bars.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch

from parkour_torchrl.errors import ConfigError

__all__ = ["ChaseVideo"]

_DEPTH_KEY = "depth"
_GATES_KEY = ("moe", "gates")


class ChaseVideo:
    """Renders one env after every policy step of its first episode into an MP4 (OpenCV's ``mp4v``).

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
                 elevation: float = -20.0, panels: bool = True):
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
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance, self.camera.azimuth, self.camera.elevation = distance, azimuth, elevation
        self.frames = 0
        self._renderer: mujoco.Renderer | None = None
        self._model: mujoco.MjModel | None = None
        self._data: mujoco.MjData | None = None
        self._writer: Any = None

    def __enter__(self) -> "ChaseVideo":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _open(self, env: Any) -> None:
        if self.env_index >= env.num_envs:
            raise ConfigError(f"video env_index must be below the env's num_envs {env.num_envs}, got {self.env_index}")
        # the env's own model: its tile's geometry and randomised physics, as it is simulated
        self._model = env.sim.env_model(self.env_index)
        self._model.vis.global_.offwidth = max(self._model.vis.global_.offwidth, self.width)
        self._model.vis.global_.offheight = max(self._model.vis.global_.offheight, self.height)
        # the model has no lights and MuJoCo's default headlight leaves it nearly black
        self._model.vis.headlight.ambient[:] = 0.5
        self._model.vis.headlight.diffuse[:] = 0.6
        self._data = mujoco.MjData(self._model)
        self._renderer = mujoco.Renderer(self._model, self.height, self.width)
        self._fps = self.fps if self.fps is not None else 1.0 / (float(env.dt) * self.every)

    def __call__(self, step: Any) -> None:
        """Renders ``step`` (an :class:`~parkour_torchrl.eval.locomotion.EvalStep`) if it is due."""
        if step.step % self.every or not bool(step.active[self.env_index]):
            return  # not due, or the env's episode has ended (its trial is over)
        if self._renderer is None:
            self._open(step.env)
        i = self.env_index
        sim = step.env.sim
        self._data.qpos[:] = sim.qpos[i].detach().cpu().double().numpy()
        self._data.qvel[:] = sim.qvel[i].detach().cpu().double().numpy()
        mujoco.mj_forward(self._model, self._data)
        self.camera.lookat[:] = step.state.base_pos[i].detach().cpu().double().numpy()
        self._renderer.update_scene(self._data, self.camera)
        frame = self._renderer.render()  # (height, width, 3) RGB uint8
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
        """Finishes the file and frees the renderer (called by ``with``)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
