"""Rigid-body helpers: matrices and transforms convert both ways, rotations included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.geometry import (
    box_region,
    quaternion_multiply,
    rotation_matrix,
    transform_from_matrix,
    transform_matrix,
    transform_point,
)
from shared.messages import BBox, Point3, Quaternion, Transform

OPTICAL = Quaternion(x=-0.5, y=0.5, z=-0.5, w=0.5)  # camera_link ← optical


@pytest.mark.parametrize(
    "rotation",
    [
        Quaternion(),
        OPTICAL,
        Quaternion(z=math.sin(1.2), w=math.cos(1.2)),
        Quaternion(x=1.0, w=0.0),  # half turns: the trace is -1 and w is 0
        Quaternion(y=1.0, w=0.0),
        Quaternion(z=1.0, w=0.0),
    ],
)
def test_matrix_and_transform_round_trip(rotation: Quaternion) -> None:
    t = Transform(
        parent_frame="map",
        child_frame="cam",
        translation=Point3(x=1.0, y=-2.0, z=0.5),
        rotation=rotation,
    )
    back = transform_from_matrix(transform_matrix(t), "map", "cam")
    assert np.allclose(transform_matrix(back), transform_matrix(t))
    assert back.rotation.w >= 0.0


def test_points_and_products() -> None:
    t = Transform(
        parent_frame="base",
        child_frame="optical",
        translation=Point3(x=0.1, y=0.0, z=0.2),
        rotation=OPTICAL,
    )
    # 1 m along the optical axis (z) is 1 m ahead of the robot (x).
    assert np.allclose(transform_point(t, np.array([0.0, 0.0, 1.0])), [1.1, 0.0, 0.2])
    yaw = Quaternion(z=math.sin(math.pi / 4), w=math.cos(math.pi / 4))
    assert np.allclose(
        rotation_matrix(quaternion_multiply(yaw, yaw)), rotation_matrix(Quaternion(z=1.0, w=0.0))
    )
    with pytest.raises(ValueError):
        rotation_matrix(Quaternion(x=0.0, y=0.0, z=0.0, w=0.0))


def test_box_region_widens_the_covered_pixels_and_clips_to_the_image() -> None:
    box = BBox(x_min=10.5, y_min=4.0, x_max=20.2, y_max=9.0)
    # Columns 10..20 are covered, rows 4..8; 2 more on each side, 3 on the far sides.
    assert box_region(box, 64, 48, 2) == (8, 2, 24, 12)
    assert box_region(box, 22, 10, 2) == (8, 2, 22, 10)
    # Left of the image: an empty region.
    col0, _, col1, _ = box_region(BBox(x_min=-9.0, y_min=0.0, x_max=-5.0, y_max=1.0), 64, 48, 2)
    assert col0 >= col1
