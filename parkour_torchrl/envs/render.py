"""A chase camera over chosen environments of a ``ParkourEnv``: what ``ParkourEnv.render`` draws (:func:`render_chase`).

Each environment is rendered with MuJoCo's :class:`mujoco.Renderer` (offscreen:
``MUJOCO_GL=egl`` on a machine without a display) on that environment's own model
(``SimBackend.env_model``: its tile, its randomised physics), from a free camera that
looks at the base. One renderer per filmed environment is kept between frames and
rebuilt when the environment moves to another terrain tile (its model changes then).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from parkour_torchrl.errors import ConfigError

__all__ = ["ChaseCamera", "render_chase"]


class ChaseCamera:
    """Renders environments of a ``ParkourEnv`` from a camera that follows each one's base.

    Args:
        width, height: the frame of one environment, in pixels.
        distance, azimuth, elevation: metres from the base, degrees around it (MuJoCo's
            convention: 0 looks along +x, the way the courses run), degrees above it
            (negative: looking down).

    Examples:
        >>> import os
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> env = ParkourEnv(2, terrain={"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]},
        ...                  num_threads=1, seed=0)
        >>> _ = env.reset()
        >>> ChaseCamera(64, 48).render(env, [0, 1]).shape  # side by side
        (48, 128, 3)
    """

    def __init__(self, width: int = 480, height: int = 360, *, distance: float = 2.0, azimuth: float = 20.0,
                 elevation: float = -20.0) -> None:
        for name, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"render {name} must be an integer >= 1, got {value!r}")
        self.width, self.height = width, height
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance, self.camera.azimuth, self.camera.elevation = distance, azimuth, elevation
        # env index -> (tile key, model, data, renderer)
        self._views: dict[int, tuple[Any, mujoco.MjModel, mujoco.MjData, mujoco.Renderer]] = {}

    def _view(self, env: Any, index: int) -> tuple[mujoco.MjModel, mujoco.MjData, mujoco.Renderer]:
        tile = (int(env.terrain_levels[index]), int(env.terrain_cols[index]))
        view = self._views.get(index)
        if view is None or view[0] != tile:
            if view is not None:
                view[3].close()
            model = env.sim.env_model(index)
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
            model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
            # the model has no lights and MuJoCo's default headlight leaves it nearly black
            model.vis.headlight.ambient[:] = 0.5
            model.vis.headlight.diffuse[:] = 0.6
            view = (tile, model, mujoco.MjData(model), mujoco.Renderer(model, self.height, self.width))
            self._views[index] = view
        return view[1], view[2], view[3]

    def frame(self, env: Any, index: int) -> np.ndarray:
        """The ``(height, width, 3)`` uint8 RGB frame of environment ``index`` as it is now."""
        if isinstance(index, bool) or not 0 <= int(index) < env.num_envs:
            raise ConfigError(f"render env index must be in [0, {env.num_envs}), got {index!r}")
        index = int(index)
        model, data, renderer = self._view(env, index)
        data.qpos[:] = env.sim.qpos[index].detach().cpu().double().numpy()
        data.qvel[:] = env.sim.qvel[index].detach().cpu().double().numpy()
        mujoco.mj_forward(model, data)
        start = env.indices.base_qpos  # qpos[base_qpos : base_qpos + 3] is the base's world position
        self.camera.lookat[:] = data.qpos[start:start + 3]
        renderer.update_scene(data, self.camera)
        return renderer.render()

    def render(self, env: Any, env_ids: int | Sequence[int] = 0) -> np.ndarray:
        """The frames of ``env_ids``, side by side: ``(height, width * len(env_ids), 3)`` uint8."""
        ids = [env_ids] if isinstance(env_ids, (int, np.integer)) else list(env_ids)
        if not ids:
            raise ConfigError("render env_ids must name at least one environment")
        frames = [self.frame(env, i) for i in ids]
        return frames[0] if len(frames) == 1 else np.concatenate(frames, axis=1)

    def close(self) -> None:
        """Frees the renderers."""
        for view in self._views.values():
            view[3].close()
        self._views.clear()


def render_chase(env: Any, env_ids: int | Sequence[int] = 0, *, width: int = 480, height: int = 360,
                 distance: float = 2.0, azimuth: float = 20.0, elevation: float = -20.0) -> np.ndarray:
    """An RGB frame of ``env``'s chosen envs from its chase camera, side by side: ``ParkourEnv.render``.

    The env keeps one :class:`ChaseCamera` between calls (its renderers are rebuilt only
    when a filmed env moves to another tile) and makes a new one when the settings change.

    Args:
        env: the ``ParkourEnv``.
        env_ids: the env, or envs, to film.
        width, height: the frame of one env in pixels.
        distance, azimuth, elevation: the camera, as for ``ChaseCamera``.

    Returns:
        ``(height, width * len(env_ids), 3)`` uint8.

    Examples:
        >>> import glob, tempfile, torch
        >>> from parkour_torchrl.envs import ParkourEnv
        >>> from torchrl.envs import Compose, TransformedEnv
        >>> from torchrl.record import PixelRenderTransform, VideoRecorder
        >>> from torchrl.record.loggers import CSVLogger
        >>> flat = {"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]}
        >>> logger = CSVLogger("demo", log_dir=tempfile.mkdtemp(), video_format="pt")
        >>> env = TransformedEnv(ParkourEnv(2, terrain=flat, num_threads=1, seed=0), Compose(
        ...     PixelRenderTransform(env_ids=[0, 1], width=32, height=24), VideoRecorder(logger, tag="chase")))
        >>> _ = env.rollout(3)
        >>> env.transform[-1].dump()
        >>> torch.load(glob.glob(f"{logger.log_dir}/demo/videos/chase_0.pt")[0]).shape  # reset + 3 steps
        torch.Size([1, 4, 3, 24, 64])
    """
    settings = (width, height, distance, azimuth, elevation)
    camera = env.__dict__.get("_chase_camera")
    if camera is None or env.__dict__.get("_chase_settings") != settings:
        if camera is not None:
            camera.close()
        camera = ChaseCamera(width, height, distance=distance, azimuth=azimuth, elevation=elevation)
        env.__dict__["_chase_camera"], env.__dict__["_chase_settings"] = camera, settings
    return camera.render(env, env_ids)
