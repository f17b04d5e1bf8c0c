"""Tensor math of the simulator's state: quaternions (MuJoCo's ``(w, x, y, z)``), angles and index views.

torch has no quaternion helpers, hence the few below; the index helpers turn an index
list into a basic slice where one exists (a view, not a gather).
"""

from __future__ import annotations

import torch


def index_as_slice(index) -> slice | None:
    """``index`` (1-D ints) as an equivalent basic slice, or None if it is not an arithmetic run.

    Basic slices give views; advanced indexing on a non-leading dim opens a parallel
    region per call in ATen, which on a few shared cores costs milliseconds.

    Examples:
        >>> index_as_slice([4, 7, 10, 13]), index_as_slice([0, 2, 3])
        (slice(4, 14, 3), None)
    """
    values = [int(v) for v in index]
    if not values:
        return None
    if len(values) == 1:
        return slice(values[0], values[0] + 1, 1)
    step = values[1] - values[0]
    if step <= 0 or any(b - a != step for a, b in zip(values, values[1:])):
        return None
    return slice(values[0], values[-1] + 1, step)


def take(x: torch.Tensor, dim: int, index: torch.Tensor, as_slice: slice | None) -> torch.Tensor:
    """``x`` indexed along ``dim`` by a basic slice when there is one, else by index_select."""
    if as_slice is not None:
        return x[(slice(None),) * dim + (as_slice,)]
    return x.index_select(dim, index)


def squared_norm(vec: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean norm over a short last dim (the 2 or 3 entries of a force or velocity).

    Equals ``vec.square().sum(-1)`` bitwise (the adds run left to right, as ATen's sum
    does on so few entries; tested), about 2x cheaper: ATen's reduction kernel costs
    ~25 ns per output row when the reduced dim is this short (~60 us on (256, 9, 3)).

    Examples:
        >>> import torch
        >>> squared_norm(torch.tensor([[3.0, 4.0], [1.0, 2.0]]))
        tensor([25.,  5.])
    """
    squares = vec.square()
    total = squares[..., 0]
    for k in range(1, vec.shape[-1]):
        total = total + squares[..., k]
    return total


def quat_rotate(quat: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
    """Rotate ``vec`` (..., 3) given in the frame of unit ``quat`` (..., 4) (w, x, y, z) into the world.

    Examples:
        >>> import torch
        >>> yaw90 = torch.tensor([[0.7071068, 0.0, 0.0, 0.7071068]])
        >>> quat_rotate(yaw90, torch.tensor([[1.0, 0.0, 0.0]])).round(decimals=4)
        tensor([[0., 1., 0.]])
    """
    w = quat[..., :1]
    u = quat[..., 1:]
    # v' = v (2w^2 - 1) + 2w (u x v) + 2u (u . v)
    return vec * (2.0 * w * w - 1.0) + 2.0 * w * torch.cross(u, vec, dim=-1) + 2.0 * u * (u * vec).sum(-1, keepdim=True)


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton products ``a * b`` of quaternions (..., 4) (w, x, y, z), as MuJoCo stores them.

    Examples:
        >>> import torch
        >>> yaw90 = torch.tensor([0.7071068, 0.0, 0.0, 0.7071068])
        >>> quat_multiply(yaw90, yaw90).round(decimals=4)  # 180 degrees about z
        tensor([0., 0., 0., 1.])
    """
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack((aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw), dim=-1)


def quat_rotate_inverse(quat: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
    """Rotate world-frame ``vec`` (..., 3) into the frame of unit ``quat`` (..., 4) (w, x, y, z).

    Examples:
        >>> import torch
        >>> yaw90 = torch.tensor([[0.7071068, 0.0, 0.0, 0.7071068]])
        >>> quat_rotate_inverse(yaw90, torch.tensor([[1.0, 0.0, 0.0]])).round(decimals=4)
        tensor([[ 0., -1.,  0.]])
    """
    w = quat[..., :1]
    u = quat[..., 1:]
    # v' = v (2w^2 - 1) - 2w (u x v) + 2u (u . v): the conjugate rotation.
    return vec * (2.0 * w * w - 1.0) - 2.0 * w * torch.cross(u, vec, dim=-1) + 2.0 * u * (u * vec).sum(-1, keepdim=True)


def quat_to_rpy(quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Roll, pitch, yaw (each (...)) of unit quaternions (..., 4), (w, x, y, z), XYZ Euler angles.

    Examples:
        >>> import math, torch
        >>> q = torch.tensor([math.cos(0.25), 0.0, math.sin(0.25), 0.0])  # pitch 0.5 rad
        >>> [round(float(a), 4) for a in quat_to_rpy(q)]
        [0.0, 0.5, 0.0]
    """
    w, x, y, z = quat.unbind(-1)
    roll = torch.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = torch.asin((2.0 * (w * y - z * x)).clamp(-1.0, 1.0))
    yaw = torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def _quat_products_to_matrix() -> tuple[torch.Tensor, torch.Tensor]:
    """(16, 9) map and (9,) offset taking the outer product q q^T to the rotation matrix."""
    p = lambda a, b: 4 * a + b  # w, x, y, z = 0, 1, 2, 3
    m = torch.zeros(16, 9, dtype=torch.float64)
    for entry, terms in {
        0: ((2, 2, -2), (3, 3, -2)), 1: ((1, 2, 2), (0, 3, -2)), 2: ((1, 3, 2), (0, 2, 2)),
        3: ((1, 2, 2), (0, 3, 2)), 4: ((1, 1, -2), (3, 3, -2)), 5: ((2, 3, 2), (0, 1, -2)),
        6: ((1, 3, 2), (0, 2, -2)), 7: ((2, 3, 2), (0, 1, 2)), 8: ((1, 1, -2), (2, 2, -2)),
    }.items():
        for a, b, c in terms:
            m[p(a, b), entry] = c
    offset = torch.tensor([1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], dtype=torch.float64)
    return m, offset


_QUAT_TO_MATRIX, _MATRIX_OFFSET = _quat_products_to_matrix()
# the two constants per (device, dtype) they are used on: ``.to(quat)`` per call was two
# blocking host-to-device copies per StateReader.read on a GPU
_MATRIX_CONSTANTS: dict[tuple[torch.device, torch.dtype], tuple[torch.Tensor, torch.Tensor]] = {}


def _matrix_constants(like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    if torch.compiler.is_compiling():  # traced into the graph as constants; no dict to guard on
        return _QUAT_TO_MATRIX.to(like), _MATRIX_OFFSET.to(like)
    key = (like.device, like.dtype)
    constants = _MATRIX_CONSTANTS.get(key)
    if constants is None:
        constants = _MATRIX_CONSTANTS[key] = (_QUAT_TO_MATRIX.to(like), _MATRIX_OFFSET.to(like))
    return constants


def quat_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (n, 3, 3) of unit quaternions (n, 4) (w, x, y, z).

    One matmul over the quaternion's outer product: a few ops whatever the batch,
    where building the nine entries one by one would take dozens.

    Examples:
        >>> import torch
        >>> yaw90 = torch.tensor([[0.7071068, 0.0, 0.0, 0.7071068]], dtype=torch.float64)
        >>> (quat_to_matrix(yaw90).round(decimals=4)[0, :, 0] + 0.0).tolist()  # x axis -> world y
        [0.0, 1.0, 0.0]
    """
    outer = (quat[:, :, None] * quat[:, None, :]).reshape(-1, 16)
    m, offset = _matrix_constants(quat)
    return torch.addmm(offset, outer, m).reshape(-1, 3, 3)


def yaw_to_quat(yaw: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) of rotations by ``yaw`` about z."""
    half = 0.5 * yaw
    zero = torch.zeros_like(yaw)
    return torch.stack([half.cos(), zero, zero, half.sin()], dim=-1)


def wrap_to_pi(angle: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi)."""
    return torch.remainder(angle + torch.pi, 2.0 * torch.pi) - torch.pi
