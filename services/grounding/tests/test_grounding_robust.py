"""Unit tests of the robust method: box pixels, foreground cluster, metric standoff, yaw, map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grounding.core import (
    FreeSpace,
    GroundingError,
    GroundingParameters,
    box_pixels,
    foreground,
    paper_goal,
    robust_goal,
)
from grounding.core.robust import BoxPixels, block_means
from shared.messages import (
    BBox,
    CameraIntrinsics,
    ErrorCode,
    GoalQuery,
    GroundingMethod,
    Point3,
    Quaternion,
    Transform,
)

K = CameraIntrinsics(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
OPTICAL = "camera_color_optical_frame"
S = math.sqrt(0.5)
# Camera 0.5 m up at (1, 2) in the map, robot facing +x: map x = optical z, y = -x, z = -y.
FORWARD = Transform(
    parent_frame="map",
    child_frame=OPTICAL,
    translation=Point3(x=1.0, y=2.0, z=0.5),
    rotation=Quaternion(x=-0.5, y=0.5, z=-0.5, w=0.5),
)
# Same camera, robot yawed +90°: map x = -optical x, y = optical z.
LEFT = FORWARD.model_copy(update={"rotation": Quaternion(x=-S, y=0.0, z=0.0, w=S)})
PARAMS = GroundingParameters()
# Columns 400..439, rows 220..259; shrunk by 4 px a side: columns 404..435, rows 224..255.
BOX = BBox(x_min=400.0, y_min=220.0, x_max=440.0, y_max=260.0)


def depth_of(value: float) -> np.ndarray:
    return np.full((480, 640), value, dtype=np.float32)


def query(
    bbox: BBox = BOX,
    transform: Transform = FORWARD,
    label: str = "person",
    intrinsics: CameraIntrinsics = K,
    **extra: object,
) -> GoalQuery:
    return GoalQuery(
        request_id="r1",
        label=label,
        bbox=bbox,
        intrinsics=intrinsics,
        camera_to_map=transform,
        method=GroundingMethod.ROBUST,
        **extra,
    )


def failure(depth: np.ndarray, q: GoalQuery, free_space: FreeSpace | None = None) -> GroundingError:
    with pytest.raises(GroundingError) as info:
        robust_goal(depth, q, PARAMS, free_space)
    return info.value


def floor_distance(a: Point3, b: Point3) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)


# ---------------------------------------------------------------- hand-computed goals


def test_flat_depth_hand_computed() -> None:
    # Pixels: columns 404..435, rows 224..255, all at z = 5, in 3x3 tiles: ten full tiles
    # (columns 404..433, centres 405, 408, ..., 432) and a 2-column one (434..435, centre
    # 434.5, 6 of 9 pixels: kept); the median of the 11 tile centres is 420, rows alike 240.
    # a = (420 - 320) / 500 = 0.2, b = (240 - 240) / 500 = 0
    # optical (1.0, 0, 5.0) -> map (1 + 5, 2 - 1.0, 0.5 + 0) = (6, 1, 0.5)
    # robot (1, 2); floor line v = (5, -1), |v| = sqrt(26)
    # goal = target - 0.3 v / |v|; yaw = atan2(-1, 5)
    estimate = robust_goal(depth_of(5.0), query(), PARAMS)
    assert estimate.method is GroundingMethod.ROBUST
    assert estimate.depth_m == 5.0 and estimate.standoff_m == 0.3
    assert estimate.pixel == pytest.approx((420.0, 240.0))
    t = estimate.target
    assert (t.x, t.y, t.z) == pytest.approx((6.0, 1.0, 0.5))
    norm = math.sqrt(26.0)
    goal = estimate.goal
    assert goal.frame_id == "map"
    assert (goal.position.x, goal.position.y, goal.position.z) == pytest.approx(
        (6.0 - 0.3 * 5 / norm, 1.0 + 0.3 * 1 / norm, 0.0)
    )
    assert goal.yaw == pytest.approx(math.atan2(-1.0, 5.0))
    assert estimate.snapped_m is None


def test_yawed_robot_faces_the_target() -> None:
    # LEFT (facing +y, whose right is +x): map x = 1 + X, y = 2 + Z
    # target (1 + 1.0, 2 + 5) = (2, 7); v = (1, 5)
    estimate = robust_goal(depth_of(5.0), query(transform=LEFT), PARAMS)
    assert (estimate.target.x, estimate.target.y) == pytest.approx((2.0, 7.0))
    assert estimate.goal.yaw == pytest.approx(math.atan2(5.0, 1.0))
    assert floor_distance(estimate.goal.position, estimate.target) == pytest.approx(0.3)


def test_standoff_is_metric_off_the_optical_axis_unlike_the_paper() -> None:
    # fx = 250: a box around column 570 is 45° off the axis ((570 - 320) / 250 = 1).
    wide = K.model_copy(update={"fx": 250.0, "fy": 250.0})
    box = BBox(x_min=569.0, y_min=239.0, x_max=572.0, y_max=242.0)  # columns/rows 569..571
    q = query(bbox=box, intrinsics=wide, standoff_m=1.0)
    robust = robust_goal(depth_of(4.0), q, PARAMS)
    # The target is 4·√2 m away on the floor; the robust goal is exactly δ short of it ...
    assert floor_distance(robust.target, Point3(x=1.0, y=2.0)) == pytest.approx(4 * math.sqrt(2))
    assert floor_distance(robust.goal.position, robust.target) == pytest.approx(1.0)
    # ... while d - δ along the optical axis leaves δ·√(1 + a²) on the ray through the box
    # centre 570.5, a = 250.5 / 250 (the paper's weakness): ~δ·√2.
    paper = paper_goal(depth_of(4.0), q.model_copy(update={"method": None}), PARAMS)
    assert floor_distance(paper.goal.position, paper.target) == pytest.approx(
        math.hypot(1.0, 250.5 / 250.0)
    )


def test_standoff_table_and_override() -> None:
    assert robust_goal(depth_of(5.0), query(label="Bus_Stop"), PARAMS).standoff_m == 0.6
    assert robust_goal(depth_of(5.0), query(label="chair"), PARAMS).standoff_m == 0.5
    assert robust_goal(depth_of(5.0), query(label="fridge"), PARAMS).standoff_m == 0.3
    own = robust_goal(depth_of(5.0), query(standoff_m=1.2), PARAMS)
    assert floor_distance(own.goal.position, own.target) == pytest.approx(1.2)


def test_the_standoff_is_measured_from_the_base_when_the_query_gives_it() -> None:
    # The camera at (1, 2) looks along +x; the target is 5 m ahead at about (6, 1.6).
    camera = robust_goal(depth_of(5.0), query(), PARAMS)
    base = Point3(x=0.7, y=2.0, z=0.0)  # the base 0.3 m behind the camera
    from_base = robust_goal(depth_of(5.0), query(robot_position=base), PARAMS)
    assert from_base.target == camera.target
    t, g = from_base.target, from_base.goal.position
    assert math.hypot(t.x - g.x, t.y - g.y) == pytest.approx(0.3)  # a person's δ
    # On the line from the base, not from the camera.
    cross = (t.x - base.x) * (g.y - base.y) - (t.y - base.y) * (g.x - base.x)
    assert cross == pytest.approx(0.0, abs=1e-9)
    # Reached is judged from the base too: 0.8 m behind a target 0.5 m ahead of the camera.
    near = query(robot_position=Point3(x=0.2, y=2.0, z=0.0), standoff_m=0.6)
    assert not robust_goal(depth_of(0.5), near, PARAMS).reached
    at_camera = query(robot_position=Point3(x=1.0, y=2.0, z=0.0), standoff_m=0.6)
    assert robust_goal(depth_of(0.5), at_camera, PARAMS).reached


def test_target_within_the_standoff_is_reached_already() -> None:
    # Camera looking straight down the map z axis (identity): the target's floor position is
    # its optical (X, Y) = (0.199·z, -0.001·z), 0.199 m from the robot at z = 1.
    identity = FORWARD.model_copy(
        update={"rotation": Quaternion(), "translation": Point3(x=0.0, y=0.0, z=0.0)}
    )
    here = Point3(x=0.0, y=0.0, z=0.0)
    estimate = robust_goal(depth_of(1.0), query(transform=identity, robot_position=here), PARAMS)
    assert estimate.reached and estimate.standoff_m == 0.3  # a person
    # The goal is where the robot stands, turned to the target.
    g = estimate.goal
    assert (g.position.x, g.position.y) == (0.0, 0.0)
    t = estimate.target
    assert g.yaw == pytest.approx(math.atan2(t.y, t.x))
    assert not robust_goal(depth_of(5.0), query(), PARAMS).reached
    # With the target right above the base, the goal keeps the camera's heading (+90°: LEFT).
    t = robust_goal(depth_of(1.0), query(transform=LEFT), PARAMS).target
    above = query(transform=LEFT, robot_position=Point3(x=t.x, y=t.y, z=0.0))
    straight = robust_goal(depth_of(1.0), above, PARAMS)
    assert straight.reached and straight.goal.yaw == pytest.approx(math.pi / 2)
    # On a map the goal stays where the robot stands (nothing to snap).
    grid = FreeSpace(
        frame_id="map",
        resolution=0.1,
        origin=(-5.0, -5.0, 0.0),
        cells=np.zeros((100, 100), dtype=np.int8),
        inflation_radius_m=0.5,
    )
    on_map = robust_goal(
        depth_of(1.0), query(transform=identity, robot_position=here), PARAMS, grid
    )
    assert on_map.reached and on_map.snapped_m == 0.0 and on_map.goal.position == g.position
    # Without the robot's position, and with the paper's method, such a target is an error.
    with pytest.raises(GroundingError, match="no robot position to stay at"):
        robust_goal(depth_of(1.0), query(transform=identity), PARAMS)
    with pytest.raises(GroundingError, match="closer than the standoff"):
        paper_goal(depth_of(0.2), query(transform=identity), PARAMS)


# ---------------------------------------------------------------- which pixels


def test_box_pixels_shrink_clip_and_sample() -> None:
    assert box_pixels(BOX, 640, 480, 0.1, 20_000) == BoxPixels(224, 256, 404, 436, 1)
    assert box_pixels(BOX, 640, 480, 0.0, 20_000) == BoxPixels(220, 260, 400, 440, 1)
    # Touching and crossing the borders: clipped to the image.
    edge = BBox(x_min=-30.0, y_min=470.0, x_max=10.0, y_max=480.0)
    assert box_pixels(edge, 640, 480, 0.0, 20_000) == BoxPixels(470, 480, 0, 10, 1)
    # One pixel, and a sub-pixel box inside pixel (320, 100).
    one = BBox(x_min=320.0, y_min=100.0, x_max=321.0, y_max=101.0)
    assert box_pixels(one, 640, 480, 0.1, 20_000) == BoxPixels(100, 101, 320, 321, 1)
    tiny = BBox(x_min=320.2, y_min=100.4, x_max=320.3, y_max=100.5)
    assert box_pixels(tiny, 640, 480, 0.1, 20_000) == BoxPixels(100, 101, 320, 321, 1)
    # The whole image: 307200 pixels sampled every ceil(sqrt(307200 / 20000)) = 4th.
    whole = BBox(x_min=0.0, y_min=0.0, x_max=640.0, y_max=480.0)
    assert box_pixels(whole, 640, 480, 0.0, 20_000).stride == 4


@pytest.mark.parametrize(
    "bbox",
    [
        BBox(x_min=640.0, y_min=0.0, x_max=700.0, y_max=50.0),  # right of the image
        BBox(x_min=-50.0, y_min=10.0, x_max=0.0, y_max=50.0),  # ends where the image starts
        BBox(x_min=10.0, y_min=-90.0, x_max=50.0, y_max=-1.0),  # above
    ],
)
def test_box_outside_the_image(bbox: BBox) -> None:
    error = failure(depth_of(5.0), query(bbox=bbox))
    assert error.code is ErrorCode.GROUNDING_FAILED
    assert "outside the 640x480 image" in error.message


def test_one_pixel_box_uses_that_pixel() -> None:
    depth = depth_of(7.0)
    depth[100, 320] = 3.0
    one = BBox(x_min=320.0, y_min=100.0, x_max=321.0, y_max=101.0)
    estimate = robust_goal(depth, query(bbox=one), PARAMS)
    assert estimate.depth_m == 3.0 and estimate.pixel == (320.0, 100.0)


def test_subsampled_pixels_keep_their_image_coordinates() -> None:
    whole = BBox(x_min=0.0, y_min=0.0, x_max=640.0, y_max=480.0)
    box = box_pixels(whole, 640, 480, 0.0, 20_000)
    fg = foreground(depth_of(2.0), box, PARAMS)
    # Every 4th pixel: a 160x120 grid, 3x3 tiles of it: 54x40 tiles (the last column of tiles
    # holds one grid column, 3 of 9 pixels: dropped), centres 4 pixels (one grid step) inside.
    assert fg.valid == 160 * 120 and fg.share == 1.0
    assert set(np.unique(fg.cols)) == {4.0 + 12 * i for i in range(53)}
    assert set(np.unique(fg.rows)) == {4.0 + 12 * i for i in range(40)}


def test_tiles_average_noise_and_keep_half_valid_ones() -> None:
    patch = np.array(
        [
            [1.0, 2.0, 3.0, 0.0],
            [4.0, 5.0, 6.0, 0.0],
            [7.0, 8.0, 9.0, 10.0],
            [0.0, 0.0, 0.0, 11.0],
        ]
    )
    z, rows, cols = block_means(patch, 3)
    # Tiles (rows 0..2, cols 0..2): all 9 valid, mean 5 at (1, 1); (rows 0..2, col 3): 1 of 9
    # valid -> dropped; (row 3, cols 0..2): none; (row 3, col 3): 1 of 9 -> dropped.
    assert z.tolist() == [5.0] and rows.tolist() == [1.0] and cols.tolist() == [1.0]
    # Nothing half valid: every tile with a valid pixel counts.
    sparse = np.zeros((6, 6))
    sparse[0, 0], sparse[5, 5] = 2.0, 4.0
    z, rows, cols = block_means(sparse, 3)
    assert z.tolist() == [2.0, 4.0] and rows.tolist() == [0.0, 5.0]
    assert block_means(np.array([[3.0]]), 3)[0].tolist() == [3.0]


# ---------------------------------------------------------------- which depth


def _scene(fraction_near: float, near: float = 5.0, far: float = 9.0) -> np.ndarray:
    """Columns 404..435 of the box: the left ``fraction_near`` at ``near``, the rest ``far``."""
    depth = depth_of(far)
    split = 404 + round(32 * fraction_near)
    depth[:, 404:split] = near
    return depth


def test_nearest_dense_cluster_beats_the_background() -> None:
    # 40 % of the pixels at 5 m (columns 404..416), 60 % of the wall at 9 m behind.
    estimate = robust_goal(_scene(0.4), query(), PARAMS)
    assert estimate.depth_m == 5.0
    # The target is on the near cluster's centre: tiles of columns 404..415 (centres 405,
    # 408, 411, 414: median 409.5); the tile of 416..418 mixes 5 and 9 m (7.67 m) and is not in.
    assert estimate.pixel[0] == pytest.approx(409.5)


def test_small_foreground_clutter_is_skipped_and_large_is_taken() -> None:
    depth = _scene(0.5)
    depth[224:227, 404:436] = 2.0  # 3 of 32 rows: 9 % of the pixels, below the 15 % share
    assert robust_goal(depth, query(), PARAMS).depth_m == 5.0
    depth[224:232, 404:436] = 2.0  # 25 %: a real occluder in front
    assert robust_goal(depth, query(), PARAMS).depth_m == 2.0


def test_no_cluster_large_enough_takes_the_largest() -> None:
    # Ten depths 1..10 m, each in its own cluster of 10 % (< 15 %) but 5 m holds 19 %.
    depth = depth_of(0.0)
    values = [1, 2, 3, 4, 5, 5, 6, 7, 8, 9]
    for i, value in enumerate(values):
        depth[224 + 3 * i : 227 + 3 * i, 404:436] = value
    assert robust_goal(depth, query(), PARAMS).depth_m == 5.0


def test_flying_pixels_between_object_and_wall_do_not_bridge_them() -> None:
    depth = _scene(0.4)
    rng = np.random.default_rng(3)
    rows, cols = rng.integers(224, 256, 60), rng.integers(404, 436, 60)
    depth[rows, cols] = rng.uniform(5.2, 8.8, 60)  # 6 % mixed pixels, spread thin
    estimate = robust_goal(depth, query(), PARAMS)
    assert estimate.depth_m == pytest.approx(5.0)


def test_noise_and_holes_move_the_median_little_and_the_window_minimum_much() -> None:
    rng = np.random.default_rng(7)
    # RealSense-like: sigma = 0.005 z^2 = 0.125 m at 5 m, and 30 % holes.
    depth = (5.0 + rng.standard_normal((480, 640)) * 0.125).astype(np.float32)
    depth[rng.random((480, 640)) < 0.3] = 0.0
    robust = robust_goal(depth, query(), PARAMS)
    assert robust.depth_m == pytest.approx(5.0, abs=0.03)
    paper = paper_goal(depth, query().model_copy(update={"method": None}), PARAMS)
    assert paper.depth_m < 4.85  # the minimum of ~17 noisy pixels sits ~2 sigma short


@pytest.mark.parametrize("value", [0.0, np.nan, np.inf, -np.inf, -2.0])
def test_no_valid_depth_in_the_box(value: float) -> None:
    depth = depth_of(5.0)
    depth[224:256, 404:436] = value  # exactly the shrunk box
    error = failure(depth, query())
    assert error.code is ErrorCode.INVALID_DEPTH
    assert error.message == (
        "no valid depth in the box's 1024 sampled pixels (columns 404..435, rows 224..255)"
    )


def test_depth_and_transform_checks_are_shared_with_the_paper() -> None:
    assert failure(np.zeros((240, 320), np.float32), query()).code is ErrorCode.INVALID_DEPTH
    other = FORWARD.model_copy(update={"child_frame": "base_link"})
    assert "'base_link'" in failure(depth_of(5.0), query(transform=other)).message
    zero = FORWARD.model_copy(update={"rotation": Quaternion(x=0, y=0, z=0, w=0)})
    assert "rotation" in failure(depth_of(5.0), query(transform=zero)).message


def test_overflowing_intrinsics_are_an_error_not_a_nan_goal() -> None:
    tiny = K.model_copy(update={"fx": 1e-307})
    error = failure(depth_of(5.0), query(intrinsics=tiny))
    assert error.code is ErrorCode.GROUNDING_FAILED and "not finite" in error.message


# ---------------------------------------------------------------- with a map


def _map(cells: np.ndarray, frame: str = "map") -> FreeSpace:
    # 0.1 m cells from (0, 0): cell (col, row) covers x in [col/10, col/10 + 0.1).
    return FreeSpace(
        frame_id=frame,
        resolution=0.1,
        origin=(0.0, 0.0, 0.0),
        cells=cells,
        inflation_radius_m=0.25,
    )


def test_goal_in_free_space_stays_and_reports_zero() -> None:
    estimate = robust_goal(depth_of(5.0), query(), PARAMS, _map(np.zeros((40, 80), np.int8)))
    plain = robust_goal(depth_of(5.0), query(), PARAMS)
    assert estimate.goal == plain.goal and estimate.snapped_m == 0.0


def test_goal_in_inflated_space_moves_towards_the_robot_and_faces_the_target() -> None:
    # An obstacle 4 columns deep in front of the target (x 5.5..5.9): the goal (~5.71, 1.06)
    # lies in it. Inflated: cell centres within 2.5 cells of an occupied one (columns 53, 54);
    # the nearest free, reachable cells are in column 52 (centre x = 5.25).
    cells = np.zeros((40, 80), np.int8)
    cells[:, 55:59] = 100
    estimate = robust_goal(depth_of(5.0), query(), PARAMS, _map(cells))
    goal = estimate.goal.position
    # Column 52, and the row whose centre is nearest the goal's y (row 10, y = 1.05).
    assert (goal.x, goal.y) == pytest.approx((5.25, 1.05))
    plain = robust_goal(depth_of(5.0), query(), PARAMS).goal.position
    assert estimate.snapped_m == pytest.approx(math.hypot(plain.x - 5.25, plain.y - 1.05))
    assert estimate.goal.yaw == pytest.approx(
        math.atan2(estimate.target.y - goal.y, estimate.target.x - goal.x)
    )


def test_map_in_another_frame_is_an_error() -> None:
    error = failure(depth_of(5.0), query(), _map(np.zeros((40, 80), np.int8), frame="odom"))
    assert error.code is ErrorCode.GROUNDING_FAILED and "'odom'" in error.message
