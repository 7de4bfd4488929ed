"""Start poses for several robots: free floor, apart, beside the world's start."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sim_robot.core.goals import NavParams
from sim_robot.core.mapping import MapParams, footprints
from sim_robot.core.starts import spread_starts
from sim_robot.core.world import World, available_worlds, load_world


@pytest.mark.parametrize("name", available_worlds())
def test_several_robots_get_free_starts_apart_in_every_shipped_world(name: str) -> None:
    world = load_world(name)
    starts = spread_starts(world, [f"bot{i}" for i in range(1, 7)])
    assert starts["bot1"] == world.robot.start
    shapes = footprints(world, MapParams().max_obstacle_height)
    radius = NavParams().robot_radius
    for a, b in itertools.combinations(starts.values(), 2):
        assert math.hypot(a.x - b.x, a.y - b.y) >= 2 * radius
    for pose in starts.values():
        xs, ys = np.array([pose.x]), np.array([pose.y])
        assert min(float(s.distance(xs, ys)[0]) for s in shapes) > radius
        assert pose.yaw == world.robot.start.yaw


def test_a_walled_in_start_has_no_room_for_a_second_robot() -> None:
    corners = [(-0.4, -0.4), (0.4, -0.4), (0.4, 0.4), (-0.4, 0.4)]
    walls = [
        {"start": a, "end": b} for a, b in zip(corners, corners[1:] + corners[:1], strict=True)
    ]
    world = World.model_validate({"name": "cell", "walls": walls})
    assert list(spread_starts(world, ["bot1"])) == ["bot1"]
    with pytest.raises(ValueError, match="no free start for 2 robots"):
        spread_starts(world, ["bot1", "bot2"])
