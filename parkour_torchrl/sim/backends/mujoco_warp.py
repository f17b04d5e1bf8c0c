"""The :class:`SimBackend` over mujoco-warp: every env a world of one ``mjw.Model``/``mjw.Data``.

mujoco-warp (``pip install 'parkour-torchrl[gpu]'``: ``mujoco-warp``, ``warp-lang``)
runs MuJoCo's pipeline as Warp kernels over all worlds at once, on a CUDA GPU or, much
more slowly, on the CPU. The state and the per-environment model fields are Warp
arrays seen as torch tensors without a copy (``wp.to_torch``), so the env reads and
writes them in place, on the device they live on, in float32 (Warp's precision).

What differs from ``mujoco.batch`` (and why the rollouts of the two agree only to a
tolerance, see ``tests/envs/test_backend_parity.py``):

* float32 instead of float64 state and arithmetic;
* Warp's own collision pipeline (broadphase over ``geom_aabb``/``geom_rbound``, no
  ``bvh_aabb`` midphase, which :meth:`MujocoWarpBackend.has_model_field` reports absent);
* contacts and constraint rows live in buffers sized at construction (``nconmax``
  contacts per world on average, in one array shared by every world; ``njmax``
  constraint rows per world), where MuJoCo C grows its arena. A world whose own rows
  overflow is reported diverged by :meth:`MujocoWarpBackend.step` (its solve dropped
  constraints); an overflow of the shared contact array hits every world at once
  (mujoco-warp flags all of them), so it is not a divergence of any: it raises
  :class:`ContactOverflowError` naming the setting to raise (or, with
  ``on_overflow="warn"``, a counted warning). The soft bits (EPA's horizon, CCD, the
  height-field contact cap, solver iteration limits) are not failures at all:
  MuJoCo C too settles for a coarser contact or an unconverged solve there.
  Warp's own per-world printf of an overflow is silenced (``opt.warn_overflow = 0``):
  at 6,144 worlds it printed a line per world and step;
* ``forward`` and ``refresh_constants`` run over every world (mujoco-warp's kernels
  have no world mask; recomputing an untouched world's outputs or constants at its own
  state changes nothing it reads later). On CUDA they are captured in graphs as the
  step is: eager, the solver's ``capture_while`` reads its condition back to the host
  once per iteration.

Per-environment fields must be named at construction (``per_env_fields``): Warp
allocates an array with a world dimension only for those (``put_model(batch_sizes=)``);
the others are one copy shared by every world. Writing body masses or COMs also batches
the constants ``mj_setConst`` derives from them.

On CUDA the ``nstep`` substeps of :meth:`MujocoWarpBackend.step` are captured once in a
CUDA graph and replayed (Warp's ``ScopedCapture``), ordered after the torch work
already queued on torch's current stream, with no host synchronisation. Capture needs
Warp's memory pool on the device (mujoco-warp allocates inside a solve): without it,
or when a capture raises, the backend steps eagerly and logs one line why. The
garbage collector is held off during a capture (a collected Warp array would free
device memory inside it). The device is held with its index (``cuda:0``), as the env
normalises it, so that the env's outputs are not moved onto the device they are on.

Warp compiles its kernels the first time a model structure is stepped (about a minute
on a 2-core CPU for the Go2 on boxes) and caches them on disk (``WARP_CACHE_PATH`` or
Warp's default, ``~/.cache/warp``): later processes load them in seconds.
"""

from __future__ import annotations

import copy
import dataclasses
import gc
import logging
import os
import warnings
from typing import Callable, Hashable, Sequence

import mujoco
import numpy as np
import torch

from parkour_torchrl.sim.backends.base import SimBackend
from parkour_torchrl.sim.ops import quat_multiply, quat_rotate, quat_to_matrix

#: Constants ``mj_setConst`` derives from body masses and COMs (warp ``set_const``):
#: per-environment masses need per-environment copies of these too, or every world
#: would write its own into one shared array.
MASS_DERIVED_FIELDS: tuple[str, ...] = ("body_subtreemass", "body_invweight0", "dof_invweight0", "actuator_acc0")
_MASS_FIELDS = ("body_mass", "body_ipos", "body_inertia", "body_iquat")
#: MuJoCo C's midphase bounding volumes and same-frame flags: Warp has neither.
_C_ONLY_FIELDS = ("bvh_aabb", "geom_sameframe")
#: MuJoCo reports a bad acceleration above this (``mju_isBad``) and resets the simulation.
_BAD_QACC = 1e10

_log = logging.getLogger(__name__)

# mujoco-warp's overflow bits (``mjw.OverflowType``, mujoco-warp 4.0).
_NEFC, _NJMAX_NNZ, _BROADPHASE, _NARROWPHASE = 1 << 0, 1 << 1, 1 << 2, 1 << 3
#: Bits of a world's own buffers (its constraint rows): that world's solve dropped rows, a divergence of it.
WORLD_OVERFLOW: int = _NEFC | _NJMAX_NNZ
#: Bits of the contact array every world shares: mujoco-warp sets them in every world at once.
GLOBAL_OVERFLOW: int = _BROADPHASE | _NARROWPHASE
#: Contacts per world (on average; mujoco-warp's array is shared) and constraint rows per
#: world when ``nconmax``/``njmax`` are not given, each at least mujoco-warp's own default
#: for the model. mujoco-warp 4.0 gives a box-pool model (no height field: the small
#: config, the camera benchmark, the box course) 48 and 64; a Go2 lying on the pool in
#: random poses made up to 29 contacts and 89 constraint rows in one world (MuJoCo C,
#: 3,600 poses on the small grid and the box course, 2026-12-23; docs/gpu.md): twice that,
#: rounded up to mujoco-warp's sizes. Height-field models get mujoco-warp's larger defaults.
DEFAULT_NCONMAX: int = 64
DEFAULT_NJMAX: int = 192
#: How many :meth:`MujocoWarpBackend.step` calls on CUDA between two reads of the
#: overflow counters (a read waits for the GPU; the CPU reads every call).
OVERFLOW_CHECK_EVERY: int = 50
#: Rays (all worlds together) per ``mjw.rays`` launch of :meth:`MujocoWarpBackend.cast_rays`:
#: its points, directions and outputs take 44 bytes a ray, 5 GB for a whole 160 x 120
#: image of 6,144 worlds at once; chunks of 4 M rays take 0.2 GB.
MAX_RAYS_PER_CAST: int = 1 << 22
#: What a shared-contact-array overflow does: raise, or warn (counted in ``overflows``).
ON_OVERFLOW: tuple[str, ...] = ("raise", "warn")


class ContactOverflowError(RuntimeError):
    """mujoco-warp's contact array, shared by every world, overflowed: contacts were dropped."""


class GraphRunner:
    """Runs Warp work eagerly the first time per key, then captured in a CUDA graph and replayed.

    The first call of a key loads (or compiles) every kernel it launches: none may
    load during a capture. The second captures (with the garbage collector held off:
    a collected Warp array would free device memory inside the capture) and every
    later call replays. A key whose capture raises runs eagerly from then on, with one
    logged line; the other keys keep their graphs.

    Args:
        enabled: capture at all (CUDA with Warp's memory pool on).
        capture: ``capture(fn) -> graph``, records ``fn``'s launches.
        replay: ``replay(graph)``, launches a recorded graph.

    Examples:
        >>> log = []
        >>> runner = GraphRunner(True, capture=lambda fn: "graph", replay=lambda g: log.append(g))
        >>> for _ in range(3):
        ...     runner("step", lambda: log.append("eager"))
        >>> log
        ['eager', 'graph', 'graph']
    """

    def __init__(self, enabled: bool, capture: Callable[[Callable[[], None]], object],
                 replay: Callable[[object], None]):
        self.enabled = bool(enabled)
        self._capture, self._replay = capture, replay
        self._warm: set = set()
        self._graphs: dict = {}
        self.eager: set = set()  # the keys whose capture failed

    def __call__(self, key: Hashable, fn: Callable[[], None]) -> None:
        if not self.enabled or key in self.eager:
            fn()
            return
        if key not in self._warm:
            fn()
            self._warm.add(key)
            return
        if key not in self._graphs:
            collecting = gc.isenabled()
            gc.disable()
            try:
                self._graphs[key] = self._capture(fn)
            except Exception as error:  # any capture failure: running eagerly is always correct
                self.eager.add(key)
                _log.warning("mujoco_warp: CUDA graph capture of %r failed (%s: %s); running eagerly from now on",
                             key, type(error).__name__, error)
                fn()
                return
            finally:
                if collecting:
                    gc.enable()
        self._replay(self._graphs[key])


def _import_warp():
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as error:
        raise ImportError(
            "backend 'mujoco_warp' needs the gpu extra: pip install 'parkour-torchrl[gpu]' "
            f"(mujoco-warp, warp-lang); import failed: {error}"
        ) from None
    return wp, mjw


def normalize_device(device: torch.device | str) -> torch.device:
    """``cpu``, or ``cuda:<index>`` with the index filled in (the current device's for a bare ``cuda``).

    ``torch.device("cuda") != torch.device("cuda:0")``: the env, which normalises its
    device so, would otherwise move every output onto the device it is already on.
    """
    device = torch.device(device)
    if device.type == "cpu":
        return device
    if device.type == "cuda":
        return torch.device("cuda", device.index if device.index is not None else torch.cuda.current_device())
    raise ValueError(f"mujoco_warp runs on 'cpu' or 'cuda[:index]', got device {device}")


def _warp_device(device: torch.device) -> str:
    device = normalize_device(device)
    return "cpu" if device.type == "cpu" else f"cuda:{device.index}"


def _shared_field(values: np.ndarray, like: torch.Tensor) -> torch.Tensor:
    """A model field every world shares, as a (1, ...) tensor that broadcasts over worlds."""
    return torch.as_tensor(values, dtype=like.dtype, device=like.device)[None]


class MujocoWarpBackend(SimBackend):
    """``num_envs`` worlds of ``model`` stepped by mujoco-warp.

    Args:
        model: the compiled model (robot + one tile's terrain pool).
        num_envs: number of worlds.
        per_env_fields: MjModel fields each world gets its own copy of (tile geometry,
            randomised friction, masses, gains); :meth:`model_field` serves only these.
        device: ``"cpu"`` or ``"cuda[:index]"``; ``None``: CUDA when available.
        nconmax: contacts allocated per world, on average over the worlds (one array
            holds every world's); ``None``: the larger of :data:`DEFAULT_NCONMAX` and
            mujoco-warp's default for the model. An overflow drops contacts in every
            world: see ``on_overflow``.
        njmax: constraint rows per world; ``None``: the larger of
            :data:`DEFAULT_NJMAX` and mujoco-warp's default. A world with more is
            reported diverged.
        on_overflow: ``"raise"`` a :class:`ContactOverflowError` when the contact
            array overflows, or ``"warn"`` (each time the count rises; counted in
            :attr:`overflows`). Checked every call on the CPU, every
            :data:`OVERFLOW_CHECK_EVERY` calls on CUDA (a read waits for the GPU).
        cuda_graph: capture the substeps, ``forward`` and ``refresh_constants`` in
            CUDA graphs (CUDA with Warp's memory pool only).
        quiet: silence Warp's line per loaded kernel module (``warp.config.log_level``
            raised to warnings, a process-wide setting); the environment variable
            ``PARKOUR_WARP_LOG_MODULES=1`` keeps them (``scripts/gpu_check.sh`` logs
            each module's compile or load time so).

    Examples:
        >>> import torch
        >>> from parkour_torchrl.robots.go2_model import build_go2_model
        >>> from parkour_torchrl.sim.backends.mujoco_warp import MujocoWarpBackend
        >>> sim = MujocoWarpBackend(build_go2_model(), num_envs=2, device="cpu")  # doctest: +SKIP
        >>> sim.qpos.shape, sim.dtype  # doctest: +SKIP
        (torch.Size([2, 19]), torch.float32)
    """

    name = "mujoco_warp"

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        *,
        per_env_fields: Sequence[str] = (),
        device: torch.device | str | None = None,
        nconmax: int | None = None,
        njmax: int | None = None,
        on_overflow: str = "raise",
        cuda_graph: bool = True,
        quiet: bool = True,
    ):
        self._check_sizes(num_envs, per_env_fields)
        for label, value in (("nconmax", nconmax), ("njmax", njmax)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"{label} must be an integer >= 1 or None, got {value!r}")
        if on_overflow not in ON_OVERFLOW:
            raise ValueError(f"on_overflow must be one of {ON_OVERFLOW}, got {on_overflow!r}")
        self.on_overflow = on_overflow
        wp, mjw = _import_warp()
        self._wp, self._mjw = wp, mjw
        if quiet and os.environ.get("PARKOUR_WARP_LOG_MODULES") != "1":  # Warp 1.20 logs by level; older: quiet
            if hasattr(wp, "LOG_WARNING"):
                wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
            else:
                wp.config.quiet = True
        if device is None:
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self._device = normalize_device(device)
        self._wp_device = _warp_device(self._device)
        self.model = model
        self.num_envs = num_envs

        unknown = [f for f in per_env_fields if f not in _C_ONLY_FIELDS and not self._is_batchable(f)]
        if unknown:
            raise ValueError(f"per_env_fields {unknown} cannot be set per world by mujoco-warp "
                             f"(not batched Model fields)")
        batched = {f for f in per_env_fields if f not in _C_ONLY_FIELDS}
        if batched & set(_MASS_FIELDS):
            batched |= set(MASS_DERIVED_FIELDS)
        self._per_env = frozenset(batched)
        from mujoco_warp._src.io import _default_nconmax, _default_njmax  # what make_data(None) would take

        self.nconmax = nconmax if nconmax is not None else max(DEFAULT_NCONMAX, _default_nconmax(model))
        self.njmax = njmax if njmax is not None else max(DEFAULT_NJMAX, _default_njmax(model))
        with wp.ScopedDevice(self._wp_device):
            self._m = mjw.put_model(model, batch_sizes={f: num_envs for f in sorted(batched)})
            self._d = mjw.make_data(model, nworld=num_envs, nconmax=self.nconmax, njmax=self.njmax)
        # reported by step() once for all worlds, not printed by every world's kernel thread
        self._m.opt.warn_overflow = 0
        d = self._d
        self.qpos = wp.to_torch(d.qpos)
        self.qvel = wp.to_torch(d.qvel)
        self.ctrl = wp.to_torch(d.ctrl)
        self.actuator_force = wp.to_torch(d.actuator_force)
        self.sensordata = wp.to_torch(d.sensordata)
        self.geom_xpos = wp.to_torch(d.geom_xpos)
        self._qacc = wp.to_torch(d.qacc)
        # the rest of MuJoCo's integration state (mjSTATE_INTEGRATION), cleared at reset
        self._cleared = [wp.to_torch(getattr(d, name)) for name in
                         ("act", "qacc_warmstart", "qfrc_applied", "xfrc_applied", "time")
                         if getattr(d, name, None) is not None]
        self._overflow = wp.to_torch(d.overflow) if getattr(d, "overflow", None) is not None else None
        # counted on the device (no host read per step): calls with a shared-array
        # overflow, worlds with a world overflow; read every OVERFLOW_CHECK_EVERY calls
        self._overflow_counts = torch.zeros(2, dtype=torch.long, device=self._device)
        self._overflows_seen = [0, 0]
        self._calls = 0
        self._qpos0 = torch.as_tensor(model.qpos0, dtype=self.qpos.dtype, device=self._device)
        self._fields = {name: wp.to_torch(getattr(self._m, name)) for name in sorted(self._per_env)}
        # Warp computes the pose of geoms welded to the world once, in make_data, and
        # never again (smooth.py, _geom_local_to_global): a tile's pool geoms written
        # per world must have their world pose rewritten here, at reset and forward.
        weld = model.body_weldid[model.geom_bodyid]
        mocap_root = model.body_mocapid[model.body_rootid[model.geom_bodyid]]
        static = np.flatnonzero((weld == 0) & (mocap_root == -1))
        moved = self._per_env & {"geom_pos", "geom_quat"}
        self._static_geoms = torch.as_tensor(static, device=self._device) if moved and static.size else None
        if self._static_geoms is not None:
            body = torch.as_tensor(model.geom_bodyid[static], device=self._device)
            self._geom_xmat = wp.to_torch(d.geom_xmat)
            # static bodies' world poses, as make_data computed them (world 0's: they are shared)
            self._static_body_pos = wp.to_torch(d.xpos)[0, body].clone()
            self._static_body_quat = wp.to_torch(d.xquat)[0, body].clone()
        self._stream = wp.get_stream(self._wp_device) if self._device.type == "cuda" else None
        use_graph = bool(cuda_graph) and self._device.type == "cuda"
        if use_graph and not wp.is_mempool_enabled(self._wp_device):
            _log.warning("mujoco_warp: Warp's memory pool is off on %s, which a captured solve needs "
                         "(it allocates); stepping without CUDA graphs", self._wp_device)
            use_graph = False
        self._graph = GraphRunner(use_graph, capture=self._capture, replay=self._replay)

    def _capture(self, fn: Callable[[], None]) -> object:
        with self._wp.ScopedCapture(stream=self._stream) as captured:
            fn()
        return captured.graph

    def _replay(self, graph: object) -> None:
        self._wp.capture_launch(graph)

    @property
    def _use_graph(self) -> bool:
        return self._graph.enabled

    @staticmethod
    def _is_batchable(name: str) -> bool:
        _, mjw = _import_warp()
        for field in dataclasses.fields(mjw.Model):
            if field.name == name:
                shape = getattr(field.type, "shape", ())
                return bool(shape) and shape[0] == "*"
        return False

    @property
    def device(self) -> torch.device:
        return self._device

    # ------------------------------------------------------------------ stepping
    def _launch(self, fn) -> None:
        """Run ``fn`` (Warp launches) ordered after, and before, the torch work on torch's stream."""
        wp = self._wp
        if self._stream is None:
            with wp.ScopedDevice(self._wp_device):
                fn()
            return
        torch_stream = wp.stream_from_torch(torch.cuda.current_stream(self._device))
        self._stream.wait_stream(torch_stream)
        with wp.ScopedDevice(self._wp_device), wp.ScopedStream(self._stream):
            fn()
        torch_stream.wait_stream(self._stream)

    def _substeps(self, nstep: int) -> None:
        for _ in range(nstep):
            self._mjw.step(self._m, self._d)

    def _run(self, key: Hashable, fn: Callable[[], None]) -> None:
        """``fn``'s Warp launches, ordered on torch's stream, through the graph runner on CUDA."""
        self._launch(lambda: self._graph(key, fn))

    def step(self, nstep: int) -> torch.Tensor:
        if isinstance(nstep, bool) or not isinstance(nstep, int) or nstep < 1:
            raise ValueError(f"nstep must be an integer >= 1, got {nstep!r}")
        if self._overflow is not None:
            self._overflow.zero_()
        self._run(("step", nstep), lambda: self._substeps(nstep))
        failed = ~(torch.isfinite(self.qpos).all(dim=1) & torch.isfinite(self.qvel).all(dim=1))
        failed |= (self._qacc.abs() > _BAD_QACC).any(dim=1)
        if self._overflow is not None:
            world = (self._overflow & WORLD_OVERFLOW) != 0
            failed |= world
            self._overflow_counts[0] += ((self._overflow & GLOBAL_OVERFLOW) != 0).any()
            self._overflow_counts[1] += world.sum()
            self._calls += 1
            if self._device.type == "cpu" or self._calls % OVERFLOW_CHECK_EVERY == 0:
                self.check_overflow()
        return failed

    @property
    def overflows(self) -> dict[str, int]:
        """Counts so far: ``contact_array`` (step calls whose shared contact array overflowed)
        and ``constraint_rows`` (worlds whose constraint rows overflowed, reported diverged).
        Reading them waits for the device."""
        calls, worlds = (int(v) for v in self._overflow_counts.tolist())
        return {"contact_array": calls, "constraint_rows": worlds}

    def check_overflow(self) -> None:
        """Report the overflows counted since the last check (a host read).

        Raises:
            ContactOverflowError: the shared contact array overflowed and ``on_overflow`` is ``"raise"``.
        """
        counts = self.overflows
        calls, worlds = counts["contact_array"], counts["constraint_rows"]
        new_calls, new_worlds = calls - self._overflows_seen[0], worlds - self._overflows_seen[1]
        self._overflows_seen = [calls, worlds]
        if new_worlds:
            warnings.warn(f"mujoco_warp: {new_worlds} world(s) had more than njmax={self.njmax} constraint rows "
                          f"({worlds} so far) and were reported diverged; raise the env's njmax setting",
                          RuntimeWarning, stacklevel=3)
        if new_calls:
            message = (f"mujoco_warp: the contact array of all {self.num_envs} worlds overflowed in {new_calls} "
                       f"step call(s) ({calls} so far): more than nconmax={self.nconmax} contacts per world on "
                       f"average, so contacts were dropped in every world; raise the env's nconmax setting "
                       f"(e.g. nconmax={2 * self.nconmax})")
            if self.on_overflow == "raise":
                raise ContactOverflowError(message)
            warnings.warn(message, RuntimeWarning, stacklevel=3)

    def reset(self, env_ids: torch.Tensor) -> None:
        ids = env_ids.to(self._device)
        self.qpos[ids] = self._qpos0
        for tensor in (self.qvel, self.ctrl, *self._cleared):
            tensor.index_fill_(0, ids, 0)
        self._place_static_geoms(ids)

    def forward(self, env_ids: torch.Tensor) -> None:
        self._place_static_geoms(env_ids.to(self._device))
        self._run("forward", lambda: self._mjw.forward(self._m, self._d))

    def _place_static_geoms(self, ids: torch.Tensor) -> None:
        """World poses of the world-welded geoms of worlds ``ids`` from their (written) local poses."""
        if self._static_geoms is None or ids.numel() == 0:
            return
        geoms = self._static_geoms
        pos = self._fields["geom_pos"] if "geom_pos" in self._fields else _shared_field(self.model.geom_pos, self.qpos)
        quat = self._fields["geom_quat"] if "geom_quat" in self._fields else _shared_field(self.model.geom_quat, self.qpos)
        local_pos = pos[ids[:, None], geoms[None, :]]  # (k, G, 3)
        local_quat = quat[ids[:, None], geoms[None, :]]  # (k, G, 4) w, x, y, z
        body_quat = self._static_body_quat.expand_as(local_quat)
        world_pos = self._static_body_pos + quat_rotate(body_quat, local_pos)
        world_mat = quat_to_matrix(quat_multiply(body_quat, local_quat).reshape(-1, 4)).reshape(*local_quat.shape[:2], 3, 3)
        self.geom_xpos[ids[:, None], geoms[None, :]] = world_pos.to(self.geom_xpos.dtype)
        self._geom_xmat[ids[:, None], geoms[None, :]] = world_mat.to(self._geom_xmat.dtype)

    def refresh_constants(self, env_ids: torch.Tensor) -> None:
        # restore=True: set_const works in d's buffers and puts the state back
        self._run("set_const", lambda: self._mjw.set_const(self._m, self._d))

    # ------------------------------------------------------------------ model fields
    def has_model_field(self, name: str) -> bool:
        return name not in _C_ONLY_FIELDS and hasattr(self._m, name)

    def model_field(self, name: str) -> torch.Tensor:
        field = self._fields.get(name)
        if field is None:
            if not self.has_model_field(name):
                raise ValueError(f"model field {name!r} does not exist in mujoco-warp")
            raise ValueError(f"model field {name!r} is not per environment: name it in per_env_fields "
                             f"(per environment now: {sorted(self._fields)})")
        return field

    def cast_rays(
        self,
        origins: torch.Tensor,
        directions: torch.Tensor,
        *,
        exclude_tree: int | None = None,
        env_ids: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """:meth:`SimBackend.cast_rays` by ``mjw.rays`` (kernels over every world, :data:`MAX_RAYS_PER_CAST` rays each).

        The kernel reads ``geom_xpos``/``geom_xmat``: geoms welded to the world hold
        the poses :meth:`reset` and :meth:`forward` place them at, the others those of
        the last step's outputs. So when a geom that moves can be hit (one outside
        ``exclude_tree``) the worlds' kinematics are run first (``mjw.kinematics``:
        body and geom poses only; the state is untouched and the next step recomputes
        them, so the trajectory stays the same); a camera on the robot that excludes
        the robot hits static terrain only and skips it. Every world's rays are cast
        (kernels run over all worlds); those of ``env_ids`` are returned. The robot's
        geoms are moved to a ray group of their own in this backend's Warp model (see
        :meth:`SimBackend._ray_groups`); :meth:`env_model` is unaffected.
        """
        wp, mjw = self._wp, self._mjw
        mask, needs_kinematics = self._ray_setup(exclude_tree)
        n = self.num_envs
        num_rays = directions.shape[-2]
        ids = None if env_ids is None else env_ids.to(self._device)
        k = n if ids is None else ids.numel()
        origins = origins.detach().to(device=self._device, dtype=torch.float32)
        directions = directions.detach().to(device=self._device, dtype=torch.float32)
        from mujoco_warp._src.types import vec6  # the type mjw.rays' geomgroup is declared with

        group_mask = vec6(*mask)
        if needs_kinematics:
            self._launch(lambda: mjw.kinematics(self._m, self._d))
        # every world casts (the kernel runs over all of them) a chunk of rays at a time:
        # the kernel's inputs and outputs are (nworld, nray), several GB at once at scale
        chunk = max(1, min(num_rays, MAX_RAYS_PER_CAST // n))
        out = torch.empty(k, num_rays, dtype=torch.float32, device=self._device)
        buffers = self.__dict__.setdefault("_ray_buffers", {})
        for begin in range(0, num_rays, chunk):
            stop = min(begin + chunk, num_rays)
            count = stop - begin
            pnt = (origins if origins.shape[-2] == 1 else origins[:, begin:stop]).expand(k, count, 3)
            vec = directions[:, begin:stop].expand(k, count, 3)
            if ids is not None:
                # row i of the kernel's input is world i; the worlds not asked for cast a ray
                # up from far above everything, which hits nothing
                full_pnt = pnt.new_zeros(n, count, 3)
                full_pnt[..., 2] = 1e6
                full_vec = torch.zeros_like(full_pnt)
                full_vec[..., 2] = 1.0
                full_pnt[ids], full_vec[ids] = pnt, vec
                pnt, vec = full_pnt, full_vec
            pnt, vec = pnt.contiguous(), vec.contiguous()
            if count not in buffers:
                with wp.ScopedDevice(self._wp_device):
                    buffers[count] = (wp.full(count, -1, dtype=int), wp.empty((n, count), dtype=float),
                                      wp.empty((n, count), dtype=int), wp.empty((n, count), dtype=wp.vec3))
            exclude, dist, geomid, normal = buffers[count]
            wp_pnt = wp.from_torch(pnt, dtype=wp.vec3)
            wp_vec = wp.from_torch(vec, dtype=wp.vec3)
            self._launch(lambda: mjw.rays(self._m, self._d, wp_pnt, wp_vec, group_mask, True, exclude, dist,
                                          geomid, normal))
            cast = wp.to_torch(dist)
            out[:, begin:stop] = cast if ids is None else cast[ids]
        return out

    def _ray_setup(self, exclude_tree: int | None) -> tuple[list[int], bool]:
        cache = self.__dict__.setdefault("_ray_setups", {})
        if exclude_tree not in cache:
            mask, group, geoms = self._ray_groups(exclude_tree)
            if group is not None:
                self._wp.to_torch(self._m.geom_group)[torch.as_tensor(geoms, device=self._device)] = group
            model = self.model
            moving = model.body_weldid[model.geom_bodyid] != 0
            moving[geoms] = False
            cache[exclude_tree] = (mask, bool(moving.any()))
        return cache[exclude_tree]

    def env_model(self, env_id: int) -> mujoco.MjModel:
        if not 0 <= int(env_id) < self.num_envs:
            raise ValueError(f"env_id must be in [0, {self.num_envs}), got {env_id!r}")
        model = copy.copy(self.model)  # MjModel's copy is a deep one
        for name, values in self._fields.items():
            target = getattr(model, name)
            target[...] = values[int(env_id)].detach().cpu().numpy().reshape(target.shape)
        return model


__all__ = [
    "ContactOverflowError",
    "DEFAULT_NCONMAX",
    "DEFAULT_NJMAX",
    "GLOBAL_OVERFLOW",
    "GraphRunner",
    "MASS_DERIVED_FIELDS",
    "MAX_RAYS_PER_CAST",
    "MujocoWarpBackend",
    "WORLD_OVERFLOW",
    "normalize_device",
]
