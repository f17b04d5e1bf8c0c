"""The simulator layer: backends behind :class:`SimBackend`, and the tensor math of their state.

Everything above (the env, the depth camera, the terrain's tile writes) reaches the
simulator only through a :class:`SimBackend` (:mod:`.backends`: ``mujoco.batch`` or
mujoco-warp, by name through :func:`make_backend`) and computes on its state with
:mod:`.ops` (quaternions in MuJoCo's ``(w, x, y, z)`` order, angle wrapping, index
views). This layer imports nothing else of the package.

Examples:
    >>> from parkour_torchrl.robots.go2_model import build_go2_model
    >>> from parkour_torchrl.sim import make_backend
    >>> make_backend("mujoco_batch", build_go2_model(), 2, num_threads=1).num_envs
    2
"""

from parkour_torchrl.sim.backends import BACKENDS, MujocoBatchBackend, SimBackend, make_backend

__all__ = ["BACKENDS", "MujocoBatchBackend", "SimBackend", "make_backend"]
