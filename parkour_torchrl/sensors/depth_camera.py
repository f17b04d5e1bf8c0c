"""A pinhole depth camera on the Go2's head, as a set of rays fixed in the camera frame.

The camera is backend-independent: its ray directions, the per-episode pose
randomisation and the image assembly are torch code here; the only call into the
simulator is :meth:`~parkour_torchrl.sim.backends.SimBackend.cast_rays`, which every
backend implements (``mujoco.batch``'s ``Batch.ray`` on CPU threads, mujoco-warp's
``rays`` kernel on CUDA or CPU). This is mjlab's ``RayCastSensor`` with a pinhole
pattern, not a rasteriser: a depth camera reports one distance per pixel, which is
one ray per pixel centre.

Frames. The camera frame has x along the optical axis, y left and z up (the robot's
body convention), so that the mount angles read as the body's: a positive rotation
about y pitches the camera down (EP ``legged_robot.py``, ``attach_camera``:
``Quat.from_euler_zyx(0, radians(angle), 0)`` with "positive pitch down"). The mount
rotation is intrinsic z-y-x (yaw, then pitch, then roll), as Isaac Gym's
``from_euler_zyx`` that EP uses. Pixel ``(i, j)`` is row ``i`` from the top and column
``j`` from the left; its ray passes through the pixel's centre, with square pixels
and the principal point at the image centre (the focal length follows from the
horizontal FOV; the vertical FOV from it and the aspect ratio).

Depth. Each pixel holds the metric z-depth: the distance of the hit point along the
optical axis, which a depth camera (the paper's RealSense D435, Isaac Gym's
``IMAGE_DEPTH``) reports; the length of the ray is larger by ``1 / cos`` of its
angle to the axis. Pixels whose ray hits nothing, or whose depth exceeds
``far``, read ``far``: the far clip of the paper's depth pipeline, so that
"nothing there" reads as "far away" after it.

Defaults are the paper's Table II camera randomisation (position Gaussian, angles and
horizontal FOV uniform), mounted on the base body, which carries the head: the
simplified Go2 has no head body.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import mujoco
import torch

from parkour_torchrl import layout
from parkour_torchrl.robots import go2
from parkour_torchrl.sensors.ray_scene import FrustumBoxScene, unsupported_reason
from parkour_torchrl.sim.backends.base import SimBackend
from parkour_torchrl.sim.ops import quat_to_matrix
from parkour_torchrl.transforms.depth import MAX_DEPTH_M

__all__ = ["DepthCamera", "DepthCameraConfig", "MAX_RAYS_PER_CAST", "pinhole_directions", "mount_rotation"]

#: Rays cast in one call of :meth:`~parkour_torchrl.sim.backends.SimBackend.cast_rays`
#: (all envs x a block of image rows): a capture of every env's whole image at once
#: allocated about 7 GB at 6,144 envs (points, directions, distances, geom ids and
#: normals of 118 M rays); in blocks of 4 M rays those take about 0.2 GB, and a capture
#: holds about 0.25 MB per env beyond them (docs/gpu.md, "The depth camera's memory").
#: 192 envs (the camera benchmark) fit in one block.
MAX_RAYS_PER_CAST: int = 1 << 22


def _pair(name: str, value, *, low: float | None = None, high: float | None = None) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"depth_camera.{name} must be a (low, high) pair, got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and a <= b):
        raise ValueError(f"depth_camera.{name} must be finite with low <= high, got {value!r}")
    if (low is not None and a <= low) or (high is not None and b >= high):
        raise ValueError(f"depth_camera.{name} must lie in ({low}, {high}), got {value!r}")
    return a, b


def _triple(name: str, value, *, non_negative: bool = False) -> tuple[float, float, float]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"depth_camera.{name} must be three numbers (x, y, z), got {value!r}") from None
    if len(out) != 3 or not all(math.isfinite(v) and (v >= 0 or not non_negative) for v in out):
        allowed = "three finite numbers >= 0" if non_negative else "three finite numbers"
        raise ValueError(f"depth_camera.{name} must be {allowed} (x, y, z), got {value!r}")
    return out


@dataclasses.dataclass(frozen=True)
class DepthCameraConfig:
    """The camera's image, mount and per-episode randomisation.

    Defaults: a 160 x 120 (W x H) image and the paper's Table II camera terms: position
    in the base frame x ~ N(0.32, 0.01), y ~ N(-0.0175, 0.0025), z ~ N(0.15, 0.02) m;
    roll (about x) ~ U[-1, 1], pitch down (about y) ~ U[21.2, 24.6], yaw (about z)
    ~ U[-1, 1] deg; horizontal FOV ~ U[85, 89] deg. A range with low == high, or a
    zero standard deviation, fixes that term.

    Attributes:
        height: image rows.
        width: image columns.
        body: the body the camera is mounted on; it must be a free-floating root (its
            pose is read from its free joint's ``qpos``), and its whole tree (the
            robot) is invisible to the camera.
        pos_mean: mean mount position in the body frame (m).
        pos_std: standard deviation of each coordinate of the mount position (m).
        roll_deg, pitch_deg, yaw_deg: uniform ranges of the mount angles (deg; pitch
            positive down).
        horizontal_fov_deg: uniform range of the horizontal field of view (deg).
        far: depth of pixels that see nothing or lie beyond it (m).
        randomize: draw the pose and FOV per episode; ``False`` mounts every camera at
            the centre of each range (the mean position, pitch 22.9 deg, FOV 87 deg).
        update_interval: policy steps between captures in an env that refreshes the
            image (EP ``depth.update_interval = 5``: 10 Hz at the 50 Hz policy rate).

    Examples:
        >>> DepthCameraConfig().pitch_deg
        (21.2, 24.6)
        >>> DepthCameraConfig(horizontal_fov_deg=(90.0, 180.0))
        Traceback (most recent call last):
        ...
        ValueError: depth_camera.horizontal_fov_deg must lie in (0.0, 180.0), got (90.0, 180.0)
    """

    height: int = layout.DEPTH_HEIGHT
    width: int = layout.DEPTH_WIDTH
    body: str = go2.BASE_BODY
    pos_mean: tuple[float, float, float] = (0.32, -0.0175, 0.15)
    pos_std: tuple[float, float, float] = (0.01, 0.0025, 0.02)
    roll_deg: tuple[float, float] = (-1.0, 1.0)
    pitch_deg: tuple[float, float] = (21.2, 24.6)
    yaw_deg: tuple[float, float] = (-1.0, 1.0)
    horizontal_fov_deg: tuple[float, float] = (85.0, 89.0)
    far: float = MAX_DEPTH_M
    randomize: bool = True
    update_interval: int = 5

    def __post_init__(self) -> None:
        for name in ("height", "width", "update_interval"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"depth_camera.{name} must be an integer >= 1, got {value!r}")
        if not isinstance(self.body, str) or not self.body:
            raise ValueError(f"depth_camera.body must be a body name, got {self.body!r}")
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        set_("pos_mean", _triple("pos_mean", self.pos_mean))
        set_("pos_std", _triple("pos_std", self.pos_std, non_negative=True))
        for name in ("roll_deg", "pitch_deg", "yaw_deg"):
            set_(name, _pair(name, getattr(self, name), low=-180.0, high=180.0))
        set_("horizontal_fov_deg", _pair("horizontal_fov_deg", self.horizontal_fov_deg, low=0.0, high=180.0))
        far = self.far
        if isinstance(far, bool) or not isinstance(far, (int, float)) or not math.isfinite(far) or far <= 0:
            raise ValueError(f"depth_camera.far must be a number > 0 (m), got {far!r}")
        set_("far", float(far))
        if not isinstance(self.randomize, bool):
            raise ValueError(f"depth_camera.randomize must be a bool, got {self.randomize!r}")

    @classmethod
    def from_value(cls, value: "DepthCameraConfig | Mapping | bool | None") -> "DepthCameraConfig | None":
        """A config from ``True`` (defaults), a dict of fields or a config; ``None``/``False``: no camera.

        Raises:
            ValueError: an unknown field, a bad value, or another type.
        """
        if value is None or value is False:
            return None
        if value is True:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            names = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(value) - names)
            if unknown:
                raise ValueError(f"depth_camera: unknown fields {unknown}; expected some of {sorted(names)}")
            return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in value.items()})
        raise ValueError(f"depth_camera must be a bool, a DepthCameraConfig, a dict of its fields or None, "
                         f"got {type(value).__name__}")


def mount_rotation(roll: torch.Tensor, pitch: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """(n, 3, 3) camera-to-body rotations ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (rad).

    Examples:
        >>> r = mount_rotation(*torch.tensor([[0.0], [math.pi / 2], [0.0]], dtype=torch.float64))
        >>> (r[0] @ torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)).round(decimals=6).tolist()  # pitched down
        [0.0, 0.0, -1.0]
    """
    cr, sr, cp, sp, cy, sy = roll.cos(), roll.sin(), pitch.cos(), pitch.sin(), yaw.cos(), yaw.sin()
    rows = (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr)
    return torch.stack(rows, dim=-1).reshape(*roll.shape, 3, 3)


def pinhole_directions(horizontal_fov: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(n, H*W, 3) camera-frame rays through the pixel centres, optical-axis component 1.

    Row-major pixel order (row 0 at the top); x forward, y left, z up. A ray's norm
    is ``1 / cos`` of its angle to the axis; cast as it is (MuJoCo's rays are
    parametric: the hit is ``origin + t * direction``), its ``t`` is the z-depth.
    :meth:`DepthCamera.world_rays` gives these rays rotated into the world.

    Examples:
        >>> d = pinhole_directions(torch.tensor([math.pi / 2]), 2, 2)  # 90 deg: the corners at 45 deg
        >>> d[0].tolist()
        [[1.0, 0.5, 0.5], [1.0, -0.5, 0.5], [1.0, 0.5, -0.5], [1.0, -0.5, -0.5]]
    """
    dtype, device = horizontal_fov.dtype, horizontal_fov.device
    # tan of the half FOV spans half the width: pixel centres at (j + 0.5 - W/2) / (W/2)
    scale = torch.tan(horizontal_fov / 2) / (width / 2)  # (n,) per pixel
    cols = torch.arange(width, dtype=dtype, device=device) + 0.5 - width / 2
    rows = torch.arange(height, dtype=dtype, device=device) + 0.5 - height / 2
    left = -cols.repeat(height)  # (R,) column j: right of the centre is -y
    up = -rows.repeat_interleave(width)  # row i: below the centre is -z
    n = horizontal_fov.shape[0]
    return torch.stack((torch.ones(n, height * width, dtype=dtype, device=device),
                        scale[:, None] * left, scale[:, None] * up), dim=-1)


class DepthCamera:
    """One depth camera per environment of a backend, mounted on a body, randomised per episode.

    Args:
        sim: the simulations.
        config: the camera (defaults: :class:`DepthCameraConfig`).
        generator: where the per-episode draws come from (a CPU ``torch.Generator``;
            ``None``: a fresh one seeded from torch's global generator).
        max_rays_per_cast: rays per ray cast (:data:`MAX_RAYS_PER_CAST`): a capture casts
            blocks of whole image rows, each block for every env at once.
        cull: cast each env's rays against only the geoms its frustum holds
            (:class:`~parkour_torchrl.sensors.ray_scene.FrustumBoxScene`: the planes and
            the boxes in view, the same image to rounding) where the backend and the
            scene allow it (``mujoco_batch``, boxes and planes on static bodies);
            ``False``, or another scene: against the whole model.

    Attributes:
        position: (n, 3) mount positions in the body frame (m).
        angles: (n, 3) mount roll, pitch (positive down) and yaw (rad).
        horizontal_fov: (n,) horizontal fields of view (rad).
        ray_scene: the culled scene the captures cast into, or ``None`` (the whole model);
            built at the first capture.

    Examples:
        >>> from parkour_torchrl.sim.backends import make_backend
        >>> from parkour_torchrl.robots.go2_model import build_go2_model
        >>> sim = make_backend("mujoco_batch", build_go2_model(), 2, num_threads=1)
        >>> sim.qpos[:, 2] = 0.42  # the robot above the ground plane, level
        >>> camera = DepthCamera(sim, DepthCameraConfig(height=12, width=16), generator=torch.Generator().manual_seed(0))
        >>> depth = camera.render()
        >>> depth.shape, depth.dtype
        (torch.Size([2, 1, 12, 16]), torch.float32)
        >>> bool(depth[:, :, 0].eq(3.0).all()), bool(depth[:, :, -1].lt(1.0).all())  # sky far, ground near
        (True, True)
    """

    def __init__(self, sim: SimBackend, config: DepthCameraConfig | None = None, *,
                 generator: torch.Generator | None = None, max_rays_per_cast: int = MAX_RAYS_PER_CAST,
                 cull: bool = True):
        if not isinstance(cull, bool):
            raise ValueError(f"cull must be a bool, got {cull!r}")
        self.cull = cull
        self.ray_scene: FrustumBoxScene | None = None
        self._scene_checked = False
        if isinstance(max_rays_per_cast, bool) or not isinstance(max_rays_per_cast, int) or max_rays_per_cast < 1:
            raise ValueError(f"max_rays_per_cast must be an integer >= 1, got {max_rays_per_cast!r}")
        self.max_rays_per_cast = max_rays_per_cast
        self.config = DepthCameraConfig() if config is None else config
        if not isinstance(self.config, DepthCameraConfig):
            raise ValueError(f"config must be a DepthCameraConfig, got {type(self.config).__name__}")
        self.sim = sim
        self.num_envs = sim.num_envs
        model = sim.model
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.config.body)
        if body < 0:
            raise ValueError(f"depth_camera.body {self.config.body!r} is not a body of the model")
        joint = int(model.body_jntadr[body])
        if model.body_parentid[body] != 0 or joint < 0 or model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"depth_camera.body {self.config.body!r} must be a free-floating root body "
                             "(a child of the world with a free joint)")
        self.body_id = body
        self._qpos_adr = int(model.jnt_qposadr[joint])
        if generator is None:
            generator = torch.Generator().manual_seed(int(torch.randint(0, 2**62, (1,))))
        self.generator = generator
        dtype, device = sim.dtype, sim.device
        self.position = torch.zeros(self.num_envs, 3, dtype=dtype, device=device)
        self.angles = torch.zeros(self.num_envs, 3, dtype=dtype, device=device)
        self.horizontal_fov = torch.zeros(self.num_envs, dtype=dtype, device=device)
        self._mount = torch.zeros(self.num_envs, 3, 3, dtype=dtype, device=device)
        # tan(half FOV) / (W / 2) per env, and the pixel centres' offsets from the image
        # centre (columns, rows): a ray in the camera frame is (1, -col * scale, -row * scale)
        self._scale = torch.zeros(self.num_envs, dtype=dtype, device=device)
        self._col_offsets = torch.arange(self.config.width, dtype=dtype, device=device) + 0.5 - self.config.width / 2
        self._row_offsets = torch.arange(self.config.height, dtype=dtype, device=device) + 0.5 - self.config.height / 2
        # the world rays of a block of rows of a whole-batch capture, written in place: a
        # fresh tensor cost more in page faults than the add that fills it (~70 of ~100 ms
        # at 192 envs, 2026-12-17); allocated at the first capture's block size
        self._directions: torch.Tensor | None = None
        self.reset()

    @property
    def num_pixels(self) -> int:
        return self.config.height * self.config.width

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """(1, H, W): the shape of one environment's image."""
        return 1, self.config.height, self.config.width

    # ------------------------------------------------------------------ pose
    def sample(self, k: int) -> dict[str, torch.Tensor]:
        """Draw ``k`` camera poses from the config (float64, CPU): ``position``, ``angles``, ``horizontal_fov``."""
        c, gen = self.config, self.generator
        f64 = torch.float64
        mean, std = torch.tensor(c.pos_mean, dtype=f64), torch.tensor(c.pos_std, dtype=f64)
        ranges = torch.tensor([c.roll_deg, c.pitch_deg, c.yaw_deg, c.horizontal_fov_deg], dtype=f64).deg2rad()
        if not c.randomize:
            centre = ranges.mean(dim=1).expand(k, 4)
            return {"position": mean.expand(k, 3).clone(), "angles": centre[:, :3].clone(),
                    "horizontal_fov": centre[:, 3].clone()}
        # one draw of each kind for all k, whatever is fixed, so that a seed gives the
        # same poses whichever ranges are degenerate
        position = mean + std * torch.randn(k, 3, generator=gen, dtype=f64)
        u = torch.rand(k, 4, generator=gen, dtype=f64)
        values = ranges[:, 0] + u * (ranges[:, 1] - ranges[:, 0])
        return {"position": position, "angles": values[:, :3], "horizontal_fov": values[:, 3]}

    def reset(self, env_ids: torch.Tensor | None = None) -> None:
        """Draw new camera poses for ``env_ids`` (``None``: all), as at the start of an episode."""
        ids = torch.arange(self.num_envs) if env_ids is None else torch.as_tensor(env_ids, dtype=torch.long).reshape(-1)
        if ids.numel() == 0:
            return
        self.set_pose(ids, **self.sample(ids.numel()))

    def set_pose(self, env_ids: torch.Tensor, *, position: torch.Tensor | None = None,
                 angles: torch.Tensor | None = None, horizontal_fov: torch.Tensor | None = None) -> None:
        """Set the mount of ``env_ids``: position (k, 3) m, angles (k, 3) roll/pitch/yaw rad, FOV (k,) rad.

        Entries left ``None`` keep their values.

        Raises:
            ValueError: a FOV outside (0, pi).
        """
        ids = torch.as_tensor(env_ids, dtype=torch.long, device=self.position.device).reshape(-1)
        dtype = self.position.dtype
        if position is not None:
            self.position[ids] = torch.as_tensor(position).to(self.position).expand(ids.numel(), 3)
        if angles is not None:
            self.angles[ids] = torch.as_tensor(angles).to(self.angles).expand(ids.numel(), 3)
        if horizontal_fov is not None:
            fov = torch.as_tensor(horizontal_fov, dtype=dtype).to(self.position.device).expand(ids.numel())
            if not bool(((fov > 0) & (fov < math.pi)).all()):
                raise ValueError(f"horizontal_fov must lie in (0, pi) rad, got {fov.tolist()}")
            self.horizontal_fov[ids] = fov
        roll, pitch, yaw = self.angles[ids].unbind(-1)
        self._mount[ids] = mount_rotation(roll, pitch, yaw)
        if horizontal_fov is not None:
            self._scale[ids] = torch.tan(self.horizontal_fov[ids] / 2) / (self.config.width / 2)

    # ------------------------------------------------------------------ rays
    def pose(self, env_ids: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(origins (k, 3), camera (k, 3, 3))``: the cameras' centres and camera-to-world rotations (columns forward, left, up)."""
        sel = slice(None) if env_ids is None else env_ids.to(self.position.device)
        base = self.sim.qpos[sel, self._qpos_adr : self._qpos_adr + 7]
        quat = base[:, 3:]
        rotation = quat_to_matrix(quat / quat.norm(dim=-1, keepdim=True))  # body -> world
        return base[:, :3] + (rotation @ self.position[sel, :, None])[..., 0], rotation @ self._mount[sel]

    def world_rays(self, env_ids: torch.Tensor | None = None,
                   rows: slice | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The cameras' pixel rays in the world at the current state.

        Args:
            env_ids: the envs (``None``: all).
            rows: the image rows (a ``slice(start, stop)``; ``None``: all).

        Returns:
            ``(origins (k, 1, 3), directions (k, R, 3))``: the camera centres and, per
            pixel of ``rows`` (row-major), the world direction whose optical-axis
            component is 1 (not a unit vector), so that ``origin + t * direction`` lies
            at z-depth ``t``. For all envs, ``directions`` is a buffer the next call of
            the same block size overwrites.
        """
        sel = slice(None) if env_ids is None else env_ids.to(self.position.device)
        row_offsets = self._row_offsets if rows is None else self._row_offsets[rows]
        origins, camera = self.pose(env_ids)
        scale = self._scale[sel, None, None]
        # (forward + column offset * left) per column plus (row offset * up) per row: one
        # (k, H, W, 3) broadcast add; a batched 3 x 3 matmul of every pixel's camera-frame
        # ray measured ~3x slower (160 vs ~50 ms at 192 envs, 2 busy cores, 2026-12-17)
        columns = camera[:, None, :, 0] - self._col_offsets[None, :, None] * (scale * camera[:, None, :, 1])
        ups = -row_offsets[None, :, None] * (scale * camera[:, None, :, 2])
        out = None
        if env_ids is None:
            shape = (self.num_envs, row_offsets.numel(), self.config.width, 3)
            if self._directions is None or self._directions.shape != shape:
                self._directions = torch.empty(shape, dtype=columns.dtype, device=columns.device)
            out = self._directions
        directions = torch.add(columns[:, None, :, :], ups[:, :, None, :], out=out)
        return origins[:, None, :], directions.reshape(directions.shape[0], -1, 3)

    def rows_per_cast(self, num_envs: int) -> int:
        """Image rows cast per call for ``num_envs`` envs: as many as :attr:`max_rays_per_cast` allows, at least one."""
        return max(1, min(self.config.height, self.max_rays_per_cast // (num_envs * self.config.width)))

    def render(self, env_ids: torch.Tensor | None = None) -> torch.Tensor:
        """(k, 1, H, W) float32 z-depth (m) of ``env_ids`` (``None``: all) at the current state.

        ``far`` where a ray hits nothing, the depth exceeds ``far`` or is not finite (a
        diverged simulation's pose). The state and the physics are unchanged (see
        :meth:`SimBackend.cast_rays`).
        """
        k = self.num_envs if env_ids is None else int(env_ids.numel())
        height, width = self.config.height, self.config.width
        cast = self._cast_function(env_ids)
        block = self.rows_per_cast(k)
        if block >= height:
            # the rays' axis component is 1: the cast's parameter is the z-depth itself
            return self.assemble(cast(*self.world_rays(env_ids)))
        depth = torch.empty(k, height * width, dtype=torch.float32, device=self.position.device)
        for start in range(0, height, block):
            rows = slice(start, min(start + block, height))
            depth[:, rows.start * width : rows.stop * width] = cast(*self.world_rays(env_ids, rows))
        return self.assemble(depth)

    def _cast_function(self, env_ids: torch.Tensor | None):
        """How this capture casts: into the culled scene, updated to the cameras' frusta now, or the whole model."""
        if self.cull and not self._scene_checked:
            self._scene_checked = True
            if unsupported_reason(self.sim, self.body_id) is None:
                self.ray_scene = FrustumBoxScene(self.sim, self.body_id)
        if self.ray_scene is None:
            return lambda origins, directions: self.sim.cast_rays(
                origins, directions, exclude_tree=self.body_id, env_ids=env_ids)
        sel = slice(None) if env_ids is None else env_ids.to(self.position.device)
        origins, camera = self.pose(env_ids)
        # the outer pixel edges: half a pixel beyond the outermost rays, so that rounding
        # in the culling never drops a box a ray meets
        half_width = self._scale[sel] * (self.config.width / 2)
        half_height = self._scale[sel] * (self.config.height / 2)
        self.ray_scene.update(self.ray_scene.visible(origins, camera, half_width, half_height, self.config.far,
                                                     env_ids), env_ids)
        return lambda origins, directions: self.ray_scene.cast(origins, directions, env_ids)

    def assemble(self, depth: torch.Tensor) -> torch.Tensor:
        """(k, 1, H, W) float32 image from per-pixel z-depths (k, R), -1 where nothing was hit."""
        depth = depth.to(torch.float32)
        far = self.config.far
        return depth.masked_fill((depth < 0) | ~(depth <= far), far).reshape(-1, *self.image_shape)  # NaN too

    def __repr__(self) -> str:
        c = self.config
        return (f"{type(self).__name__}(num_envs={self.num_envs}, {c.width}x{c.height}, body={c.body!r}, "
                f"backend={self.sim.name!r}, randomize={c.randomize})")
