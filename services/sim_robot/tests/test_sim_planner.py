"""The occupancy grid of a world and the A* planner on its inflated costs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.ros.codec import OCCUPANCY_GRID, RosCodec
from shared.ros.codes import Nav2Error
from sim_robot.core.mapping import MapParams, build_map, occupancy_grid_values
from sim_robot.core.planner import (
    CANCEL_CHECK_EVERY,
    INSCRIBED,
    LETHAL,
    Circle,
    CostParams,
    PlanCanceled,
    PlanError,
    Planner,
    inflate,
)
from sim_robot.core.world import load_world, parse_world

WORLD = parse_world(
    """
name: planner_test
walls:
  - {start: [0, 0], end: [6, 0], thickness: 0.1}
  - {start: [6, 0], end: [6, 4]}
  - {start: [6, 4], end: [0, 4]}
  - {start: [0, 4], end: [0, 0]}
  # A partition at x = 3 from the bottom wall up to y = 3: the way round is at the top.
  - {start: [3, 0], end: [3, 3]}
objects:
  - {label: drum, shape: cylinder, radius: 0.3, height: 0.9, pose: {x: 1.5, y: 2.0}}
  - label: table
    pose: {x: 4.6, y: 1.6, yaw: 0.5}
    parts:
      - {shape: box, size: [0.8, 0.4, 0.05], z: 0.7}
      - {shape: sphere, radius: 0.1, z: 2.2}    # above max_obstacle_height: not in the map
"""
)
PARAMS = CostParams()
REACH = PARAMS.inflation_radius + 0.05


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner(build_map(WORLD, MapParams(), reach=REACH), PARAMS)


def _clearance_along(planner: Planner, points: np.ndarray) -> float:
    return min(planner.clearance_at(float(x), float(y)) for x, y in points)


def test_walls_and_footprints_are_rasterised() -> None:
    grid = build_map(WORLD, MapParams(resolution=0.05, margin=0.5), reach=REACH)
    assert grid.resolution == 0.05
    x0, y0, x1, y1 = grid.bounds
    assert x0 == pytest.approx(-0.55) and y0 == pytest.approx(-0.55)
    assert x1 >= 6.55 and y1 >= 4.55
    values = grid.values()
    assert values.dtype == np.int8 and set(np.unique(values)) == {0, 100}

    def at(x: float, y: float) -> int:
        cell = grid.cell(x, y)
        assert cell is not None
        return int(values[cell])

    assert at(3.0, 1.5) == 100 and at(3.2, 1.5) == 0  # the partition, 0.1 m thick
    assert at(1.5, 2.0) == 100 and at(1.5, 2.28) == 100 and at(1.5, 2.4) == 0  # the drum
    assert at(4.6, 1.6) == 100 and grid.label_at(4.6, 1.6) == "table"
    assert at(3.5, 3.5) == 0
    assert grid.cell(-1.0, 0.0) is None
    # A rotated box: its corner along its own x axis is occupied, beside it is free.
    corner = (4.6 + 0.38 * math.cos(0.5), 1.6 + 0.38 * math.sin(0.5))
    beside = (4.6 - 0.3 * math.sin(0.5), 1.6 + 0.3 * math.cos(0.5))
    assert at(*corner) == 100 and at(*beside) == 0
    # The table's top is low enough to block; its sphere (lowest point 2.2 m) is not drawn.
    assert at(4.6, 1.6) == 100 and at(4.6, 1.6 + 0.25) == 0
    assert "wall" in grid.labels and "drum" in grid.labels


def test_the_grid_covers_the_given_points_and_is_bounded() -> None:
    grid = build_map(WORLD, MapParams(margin=0.0), reach=REACH, include=[(10.0, -2.0)])
    assert grid.cell(10.0, -2.0) is not None
    with pytest.raises(ValueError, match="exceeds"):
        build_map(WORLD, MapParams(resolution=0.01), reach=REACH, include=[(100.0, 100.0)])


def test_the_occupancy_grid_message_round_trips_through_cdr() -> None:
    grid = build_map(WORLD, MapParams(), reach=REACH)
    codec = RosCodec()
    stamp = {"sec": 1_700_000_000, "nanosec": 5}
    message = codec.build(OCCUPANCY_GRID, occupancy_grid_values(grid, "map", stamp))
    back = codec.decode(codec.encode(message), OCCUPANCY_GRID)
    assert str(back.header.frame_id) == "map"
    assert (back.header.stamp.sec, back.info.map_load_time.nanosec) == (1_700_000_000, 5)
    assert (back.info.width, back.info.height) == (grid.cols, grid.rows)
    assert back.info.resolution == pytest.approx(0.05)
    assert back.info.origin.position.x == pytest.approx(grid.origin_x)
    data = np.asarray(back.data, dtype=np.int8).reshape(grid.rows, grid.cols)
    assert np.array_equal(data, grid.values())


def test_costs_follow_nav2_inflation() -> None:
    clearance = np.array([[0.0, 0.1, 0.22, 0.3, 0.5, 0.7, 0.71, np.inf]], dtype=np.float32)
    cost = inflate(clearance, 0.05, PARAMS)
    expected = [int(252 * math.exp(-3.0 * (d - 0.22))) for d in (0.3, 0.5, 0.7)]
    assert cost.tolist() == [[LETHAL, INSCRIBED, INSCRIBED, *expected, 0, 0]]


def test_plans_around_the_partition_keeping_clear(planner: Planner) -> None:
    path = planner.plan((1.0, 1.0), (5.0, 0.8))
    assert tuple(path.points[0]) == (1.0, 1.0) and tuple(path.points[-1]) == (5.0, 0.8)
    # Up past the partition's end (y = 3) and down again: well over the 4 m straight line.
    assert path.points[:, 1].max() > 3.0
    assert 6.0 < path.length < 9.0
    assert _clearance_along(planner, path.points) > PARAMS.robot_radius
    spacing = np.hypot(*np.diff(path.points, axis=0).T)
    assert spacing.max() <= 0.05 + 1e-9
    assert path.arc[-1] == pytest.approx(spacing.sum())


def test_plans_in_the_open_are_straight(planner: Planner) -> None:
    path = planner.plan((3.7, 3.0), (5.3, 3.4))
    assert path.length == pytest.approx(math.hypot(1.6, 0.4), abs=0.02)


def test_navfn_tolerance_plans_to_the_nearest_free_cell_of_an_occupied_goal() -> None:
    grid = build_map(WORLD, MapParams(), reach=REACH)
    tolerant = Planner(grid, CostParams(goal_tolerance=0.5))
    # 0.15 m from the drum's surface: inscribed, so the plain planner refuses it (see below).
    path = tolerant.plan((1.0, 1.0), (1.5, 2.45))
    end = path.points[-1]
    clearance = math.hypot(end[0] - 1.5, end[1] - 2.0) - 0.3
    assert clearance >= PARAMS.robot_radius
    assert math.hypot(end[0] - 1.5, end[1] - 2.45) <= 0.5
    # The drum's centre is about 0.52 m from any free cell: beyond a 0.2 m tolerance, refused.
    with pytest.raises(PlanError) as caught:
        Planner(grid, CostParams(goal_tolerance=0.2)).plan((1.0, 1.0), (1.5, 2.0))
    assert caught.value.code == Nav2Error.GOAL_OCCUPIED


@pytest.mark.parametrize(
    ("goal", "code", "words"),
    [
        ((1.5, 2.0), Nav2Error.GOAL_OCCUPIED, "the goal is inside the drum"),
        ((1.5, 2.45), Nav2Error.GOAL_OCCUPIED, "from the drum, within the robot radius"),
        ((3.0, 1.0), Nav2Error.GOAL_OCCUPIED, "the goal is inside the wall"),
        ((9.0, 1.0), Nav2Error.GOAL_OUTSIDE_MAP, "the goal is outside the map (x -1.05.."),
        ((6.5, 1.0), Nav2Error.NO_VALID_PATH, "no valid path found"),
    ],
)
def test_bad_goals_get_compute_path_to_pose_codes(
    planner: Planner, goal: tuple[float, float], code: Nav2Error, words: str
) -> None:
    with pytest.raises(PlanError) as caught:
        planner.plan((1.0, 1.0), goal)
    assert caught.value.code == code
    assert words in caught.value.message
    assert caught.value.message.startswith(f"failed to plan from (1.00, 1.00) to ({goal[0]:.2f}")


def test_bad_starts_get_compute_path_to_pose_codes(planner: Planner) -> None:
    with pytest.raises(PlanError) as caught:
        planner.plan((-5.0, 1.0), (1.0, 1.0))
    assert caught.value.code == Nav2Error.START_OUTSIDE_MAP == 203
    with pytest.raises(PlanError) as caught:
        planner.plan((1.5, 2.0), (1.0, 1.0))
    assert caught.value.code == Nav2Error.START_OCCUPIED == 205
    assert "the start is inside the drum" in caught.value.message


def test_a_start_in_the_inscribed_zone_leaves_it_first(planner: Planner) -> None:
    start = (1.5, 2.4)  # 0.1 m from the drum: the robot touches it
    path = planner.plan(start, (1.5, 3.5))
    clear = [planner.clearance_at(float(x), float(y)) for x, y in path.points[:6]]
    assert clear == sorted(clear)  # straight out, never deeper
    assert _clearance_along(planner, path.points[12:]) > PARAMS.robot_radius


def test_other_robots_are_avoided_and_can_block(planner: Planner) -> None:
    other = Circle("robot bot2", 4.5, 2.8, 0.22)
    path = planner.plan((3.7, 2.8), (5.3, 2.8), [other])
    d = np.hypot(path.points[:, 0] - other.x, path.points[:, 1] - other.y) - other.radius
    assert d.min() > PARAMS.robot_radius
    assert planner.path_blocked(path, 0, [Circle("robot bot3", 4.5, path.points[40, 1], 0.2)], 0.2)
    assert not planner.path_blocked(path, 0, [other], 0.2)
    # Robots across the gap above the partition (y 3 .. 4) leave no way through.
    wall = [Circle("robot bot2", 3.0, 3.2, 0.22), Circle("robot bot3", 3.0, 3.75, 0.22)]
    with pytest.raises(PlanError) as caught:
        planner.plan((1.0, 1.0), (5.0, 0.8), wall)
    assert caught.value.code == Nav2Error.NO_VALID_PATH


def test_shipped_worlds_plan_between_their_start_and_far_corners() -> None:
    world = load_world("exp2_person_mailbox")
    grid = build_map(world, MapParams(), reach=REACH, include=[(0.0, 0.0)])
    planner = Planner(grid, PARAMS)
    path = planner.plan((0.0, 0.0), (8.3, 4.3))
    assert path.length == pytest.approx(math.hypot(8.3, 4.3), rel=0.05)
    with pytest.raises(PlanError) as caught:
        planner.plan((0.0, 0.0), (5.0, -1.0))
    assert caught.value.code == Nav2Error.GOAL_OCCUPIED
    assert "inside the mailbox" in caught.value.message


def test_a_plan_stops_soon_after_its_cancel_checker_says_so(planner: Planner) -> None:
    asked: list[int] = []

    def canceled() -> bool:
        asked.append(1)
        return len(asked) == 3

    # Round the partition: thousands of cells expanded.
    full = planner.plan((1.0, 1.0), (5.0, 0.8), canceled=lambda: False)
    assert full.expansions > 3 * CANCEL_CHECK_EVERY
    with pytest.raises(PlanCanceled, match=f"after {3 * CANCEL_CHECK_EVERY} cells"):
        planner.plan((1.0, 1.0), (5.0, 0.8), canceled=canceled)
    assert len(asked) == 3
