"""Rigid-body math on the message types: quaternions, rotation matrices, transforms."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from shared.messages import BBox, Point3, Quaternion, Transform

FloatArray = npt.NDArray[np.float64]


def quaternion_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """Return the rotation ``a · b`` (apply ``b`` first)."""
    return Quaternion(
        w=a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
        x=a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
        y=a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
        z=a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
    )


def rotation_matrix(q: Quaternion) -> FloatArray:
    """Return the 3×3 rotation matrix of a quaternion (normalised first).

    Raises ``ValueError`` for a zero or non-finite quaternion, which is no rotation.
    """
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"not a rotation quaternion: {q.x}, {q.y}, {q.z}, {q.w}")
    x, y, z, w = q.x / norm, q.y / norm, q.z / norm, q.w / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def transform_matrix(t: Transform) -> FloatArray:
    """Return the 4×4 homogeneous matrix of ``parent ← child``."""
    m = np.eye(4)
    m[:3, :3] = rotation_matrix(t.rotation)
    m[:3, 3] = (t.translation.x, t.translation.y, t.translation.z)
    return m


def transform_point(t: Transform, point: FloatArray) -> FloatArray:
    """Map a point from ``t.child_frame`` to ``t.parent_frame``."""
    offset = np.array([t.translation.x, t.translation.y, t.translation.z], dtype=np.float64)
    result: FloatArray = rotation_matrix(t.rotation) @ point + offset
    return result


def transform_from_matrix(matrix: FloatArray, parent_frame: str, child_frame: str) -> Transform:
    """Return the transform of a 4×4 rigid matrix ``parent ← child`` (quaternion with w ≥ 0)."""
    r = matrix[:3, :3]
    trace = float(np.trace(r))
    w = math.sqrt(max(0.0, 1.0 + trace)) / 2.0
    # |q_i| from the diagonal, its sign from the antisymmetric part (w >= 0).
    x, y, z = (
        math.copysign(math.sqrt(max(0.0, 1.0 + 2.0 * r[i, i] - trace)) / 2.0, r[k, j] - r[j, k])
        for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1))
    )
    t = matrix[:3, 3]
    return Transform(
        parent_frame=parent_frame,
        child_frame=child_frame,
        translation=Point3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        rotation=Quaternion(x=x, y=y, z=z, w=w),
    )


def box_region(bbox: BBox, width: int, height: int, margin: int) -> tuple[int, int, int, int]:
    """Return the pixels ``[col0, col1) x [row0, row1)`` a box covers, widened, in the image.

    With box edges in pixel-edge coordinates (pixel ``c`` spans ``[c, c + 1)``, as the VLM's
    boxes), the box covers columns ``floor(x_min)`` to ``ceil(x_max) - 1``. ``margin`` pixels
    are added on every side and one more on the far sides, so the region also holds the paper's
    window of radius ``margin`` around ``round(centre)`` (``grounding``'s ``pixel_index``).
    The region is clipped to a ``width`` x ``height`` image and may be empty (``col0 >= col1``
    or ``row0 >= row1``).
    """
    col0 = max(math.floor(bbox.x_min) - margin, 0)
    row0 = max(math.floor(bbox.y_min) - margin, 0)
    col1 = min(math.ceil(bbox.x_max) + margin + 1, width)
    row1 = min(math.ceil(bbox.y_max) + margin + 1, height)
    return col0, row0, col1, row1
