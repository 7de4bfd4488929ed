"""The occupancy-grid side of the robust goal: inflation, regions, snapping to free space."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from grounding.core import FreeSpace, GroundingError
from grounding.core.freespace import first_cheapest, inflate, label_regions
from shared.messages import ErrorCode


def grid(cells: np.ndarray, *, inflation: float = 0.0, yaw: float = 0.0) -> FreeSpace:
    # 0.1 m cells; cell (col, row) covers x in [col / 10, col / 10 + 0.1) when yaw = 0.
    return FreeSpace(
        frame_id="/map",
        resolution=0.1,
        origin=(0.0, 0.0, yaw),
        cells=cells,
        inflation_radius_m=inflation,
    )


def reference_labels(free: np.ndarray) -> np.ndarray:
    """Plain BFS flood fill, 4-connected: the regions label_regions must find."""
    labels = np.zeros(free.shape, dtype=np.int32)
    h, w = free.shape
    count = 0
    for r0 in range(h):
        for c0 in range(w):
            if not free[r0, c0] or labels[r0, c0]:
                continue
            count += 1
            labels[r0, c0] = count
            todo = deque([(r0, c0)])
            while todo:
                r, c = todo.popleft()
                for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                    if 0 <= rr < h and 0 <= cc < w and free[rr, cc] and not labels[rr, cc]:
                        labels[rr, cc] = count
                        todo.append((rr, cc))
    return labels


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two labellings group the same cells (label numbers may differ)."""
    if not np.array_equal(a > 0, b > 0):
        return False
    pairs = set(zip(a[a > 0].tolist(), b[b > 0].tolist(), strict=True))
    return len(pairs) == len({p for p, _ in pairs}) == len({q for _, q in pairs})


# ---------------------------------------------------------------- preparation


def test_inflation_is_a_disc_of_cell_centres() -> None:
    occupied = np.zeros((7, 7), dtype=bool)
    occupied[3, 3] = True
    # Radius 1.5 cells: offsets with dx² + dy² <= 2.25 — the 3x3 block, not (±2, 0).
    expected = np.zeros((7, 7), dtype=bool)
    expected[2:5, 2:5] = True
    assert np.array_equal(inflate(occupied, 1.5), expected)
    assert np.array_equal(inflate(occupied, 0.0), occupied)
    corner = np.zeros((3, 4), dtype=bool)
    corner[0, 0] = True
    assert inflate(corner, 2.0).sum() == 6  # (0,0) (0,1) (0,2) (1,0) (1,1) (2,0)


@settings(deadline=None, max_examples=100)
@given(
    occupied=hnp.arrays(
        np.bool_, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=20)
    ),
    radius=st.one_of(st.floats(0.0, 12.0), st.sampled_from([1.0, 2.0, math.sqrt(2), 5.0])),
)
def test_inflation_matches_the_definition(occupied: np.ndarray, radius: float) -> None:
    h, w = occupied.shape
    expected = np.zeros_like(occupied)
    for r, c in zip(*np.nonzero(occupied), strict=True):
        rows, cols = np.indices((h, w))
        expected |= (rows - r) ** 2 + (cols - c) ** 2 <= radius * radius + 1e-9
    assert np.array_equal(inflate(occupied, radius), expected)


def test_unknown_and_occupied_cells_are_not_free() -> None:
    cells = np.array([[0, 100, -1, 64, 65, 25]], dtype=np.int8)
    assert grid(cells).free.tolist() == [[True, False, False, True, False, True]]


def test_label_regions_hand_made() -> None:
    free = np.array(
        [
            [1, 1, 0, 1],
            [0, 1, 0, 1],
            [1, 0, 0, 1],
            [1, 1, 1, 1],
        ],
        dtype=bool,
    )
    labels = label_regions(free)
    # Top-left pair plus (1, 1) is one region; (2, 0) joins the right column through row 3;
    # (0, 1)-(1, 1) touches (2, 0) only diagonally, which does not connect.
    assert same_partition(labels, reference_labels(free))
    assert labels[0, 0] == labels[1, 1] != labels[2, 0] == labels[0, 3]
    assert label_regions(np.zeros((3, 3), dtype=bool)).max() == 0


@settings(deadline=None, max_examples=150)
@given(hnp.arrays(np.bool_, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=24)))
def test_label_regions_matches_a_flood_fill(free: np.ndarray) -> None:
    assert same_partition(label_regions(free), reference_labels(free))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"resolution": 0.0},
        {"resolution": math.nan},
        {"origin": (math.inf, 0.0, 0.0)},
        {"cells": np.zeros((0, 3), np.int8)},
        {"cells": np.zeros(5, np.int8)},
        {"inflation_radius_m": -1.0},
    ],
)
def test_unusable_grids_are_refused(kwargs: dict[str, object]) -> None:
    args: dict[str, object] = {
        "frame_id": "map",
        "resolution": 0.1,
        "origin": (0.0, 0.0, 0.0),
        "cells": np.zeros((3, 3), np.int8),
        "inflation_radius_m": 0.2,
    }
    args.update(kwargs)
    with pytest.raises(ValueError):
        FreeSpace(**args)  # type: ignore[arg-type]


def test_cells_and_centres_with_a_rotated_origin() -> None:
    straight = grid(np.zeros((10, 20), np.int8))
    assert straight.frame_id == "map"
    assert straight.cell_of(0.05, 0.05) == (0, 0)
    assert straight.cell_of(1.23, 0.47) == (12, 4)
    assert straight.cell_of(-0.01, 0.0) == (-1, 0)
    assert straight.centre_of(12, 4) == pytest.approx((1.25, 0.45))
    # Origin yawed +90°: the grid's columns run along map +y, its rows along map -x.
    turned = grid(np.zeros((10, 20), np.int8), yaw=math.pi / 2)
    assert turned.cell_of(-0.45, 1.25) == (12, 4)
    assert turned.centre_of(12, 4) == pytest.approx((-0.45, 1.25))


# ---------------------------------------------------------------- snapping


def test_free_reachable_goal_stays() -> None:
    snap = grid(np.zeros((20, 20), np.int8)).snap((1.23, 1.57), (0.5, 0.5), 1.0)
    assert (snap.x, snap.y, snap.moved_m) == (1.23, 1.57, 0.0)


def test_goal_in_an_obstacle_moves_to_the_robots_side() -> None:
    # A 2 m wide block over columns 8..11 (x 0.8..1.2) and all rows; the robot left of it.
    cells = np.zeros((20, 30), np.int8)
    cells[5:15, 8:12] = 100
    space = grid(cells)
    # Goal (1.02, 1.02) in the block: column 12 (centre x 1.25) is 0.23 m away but 0.23 m
    # farther from the robot than the goal, cost 0.46; column 7 (x 0.75) is 0.27 m away on the
    # robot's side, cost 0.27: it wins. Row 10 (y 1.05) is the nearest row.
    snap = space.snap((1.02, 1.02), (0.2, 1.02), 1.0)
    assert (snap.x, snap.y) == pytest.approx((0.75, 1.05))
    assert snap.moved_m == pytest.approx(math.hypot(0.27, 0.03))
    # From the other side the same goal moves to the other face.
    other = space.snap((1.02, 1.02), (2.8, 1.02), 1.0)
    assert (other.x, other.y) == pytest.approx((1.25, 1.05))
    # Nearest alone is not the rule: a far face much nearer than the robot's face still wins
    # (goal at x 1.18: column 12 is 0.07 m away, cost 0.14; column 7 is 0.43 m away).
    near_far_face = space.snap((1.18, 1.02), (0.2, 1.02), 1.0)
    assert near_far_face.x == pytest.approx(1.25)


def test_free_goal_behind_a_wall_moves_to_the_reachable_side() -> None:
    # A wall on column 10 splits the grid; the goal is free but on the far side.
    cells = np.zeros((20, 20), np.int8)
    cells[:, 10] = 100
    space = grid(cells, inflation=0.15)  # columns 9 and 11 are inflated too
    snap = space.snap((1.25, 1.02), (0.3, 1.02), 1.0)
    assert (snap.x, snap.y) == pytest.approx((0.85, 1.05))


def test_robot_in_inflated_space_takes_the_nearest_free_region() -> None:
    cells = np.zeros((20, 20), np.int8)
    cells[:, 10] = 100
    space = grid(cells, inflation=0.15)
    # The robot at x = 0.95 (column 9, inflated) belongs with the left side.
    snap = space.snap((1.6, 1.0), (0.95, 1.0), 1.0)
    assert snap.x == pytest.approx(0.85)


def test_goal_off_the_grid_moves_onto_it() -> None:
    space = grid(np.zeros((10, 10), np.int8))
    snap = space.snap((1.3, 0.52), (0.5, 0.5), 0.5)
    assert (snap.x, snap.y) == pytest.approx((0.95, 0.55))


def test_robot_off_the_free_space_is_an_error() -> None:
    space = grid(np.zeros((10, 10), np.int8))
    with pytest.raises(GroundingError) as info:
        space.snap((0.5, 0.5), (5.0, 5.0), 1.0)
    assert info.value.code is ErrorCode.GROUNDING_FAILED
    assert "robot at (5.00, 5.00) is not in the map's free space" in info.value.message


def test_no_reachable_cell_near_the_goal_is_an_error() -> None:
    cells = np.zeros((10, 40), np.int8)
    cells[:, 10:30] = 100
    with pytest.raises(GroundingError) as info:
        grid(cells).snap((2.0, 0.5), (0.3, 0.5), 0.5)
    assert info.value.code is ErrorCode.GROUNDING_FAILED
    assert "no free cell reachable from the robot lies within 0.5 m" in info.value.message


def test_unknown_space_is_not_a_goal() -> None:
    cells = np.zeros((10, 20), np.int8)
    cells[:, 12:] = -1
    snap = grid(cells).snap((1.5, 0.55), (0.3, 0.55), 1.0)
    assert (snap.x, snap.y) == pytest.approx((1.15, 0.55))


@settings(deadline=None, max_examples=100)
@given(
    cells=hnp.arrays(
        np.int8,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=16),
        elements=st.sampled_from([-1, 0, 0, 0, 30, 65, 100]),
    ),
    inflation=st.floats(0.0, 0.4),
    yaw=st.floats(-math.pi, math.pi),
    goal=st.tuples(st.floats(-1.0, 2.5), st.floats(-1.0, 2.5)),
    robot=st.tuples(st.floats(-1.0, 2.5), st.floats(-1.0, 2.5)),
    reach=st.floats(0.05, 2.0),
)
def test_snap_gives_a_reachable_free_cell_or_an_error(
    cells: np.ndarray,
    inflation: float,
    yaw: float,
    goal: tuple[float, float],
    robot: tuple[float, float],
    reach: float,
) -> None:
    space = grid(cells, inflation=inflation, yaw=yaw)
    try:
        snap = space.snap(goal, robot, reach)
    except GroundingError as exc:
        assert exc.code is ErrorCode.GROUNDING_FAILED and exc.message
        return
    region = space.region_at(snap.x, snap.y)
    assert region > 0
    assert snap.moved_m <= reach + 1e-9
    assert snap.moved_m == pytest.approx(math.hypot(snap.x - goal[0], snap.y - goal[1]))
    robot_region = space.region_at(*robot)
    if robot_region:
        assert region == robot_region


@settings(max_examples=300, deadline=None)
@given(
    st.integers(min_value=1, max_value=60).flatmap(
        lambda n: st.tuples(
            hnp.arrays(np.float64, n, elements=st.sampled_from([0.0, 0.5, 1.25, 2.0])),
            hnp.arrays(np.float64, n, elements=st.sampled_from([0.0, 0.1, 3.0])),
        )
    )
)
def test_first_cheapest_is_lexsorts_first(arrays: tuple[np.ndarray, np.ndarray]) -> None:
    cost, tie = arrays  # few distinct values: ties on both keys are common
    assert first_cheapest(cost, tie) == int(np.lexsort((tie, cost))[0])
