"""The object memory core: sightings merged per site, bounded, forgotten when contradicted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coordinator.core.memory import ObjectMemory, ago, approach_goal, in_view, same_label
from shared.geometry import transform_from_matrix
from shared.messages import CameraIntrinsics, Point3

K = CameraIntrinsics(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)


def _camera(x: float = 0.0, y: float = 0.0, yaw: float = 0.0):
    """map <- optical frame of a camera at (x, y, 0.5) looking along ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    forward, left = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = -left, [0.0, 0.0, -1.0], forward  # optical x right, y down
    m[:3, 3] = (x, y, 0.5)
    return transform_from_matrix(m, "map", "camera_color_optical_frame")


def test_a_point_is_in_view_only_ahead_inside_the_image_and_within_range() -> None:
    camera = _camera(yaw=0.0)
    assert in_view(Point3(x=3.0, y=0.0, z=0.5), camera, K, max_range_m=6.0)
    assert not in_view(Point3(x=-3.0, y=0.0), camera, K, max_range_m=6.0)  # behind
    assert not in_view(Point3(x=3.0, y=5.0), camera, K, max_range_m=6.0)  # far to the left
    assert not in_view(Point3(x=9.0, y=0.0), camera, K, max_range_m=6.0)  # too far
    assert in_view(Point3(x=0.0, y=3.0, z=0.5), _camera(yaw=math.pi / 2), K, max_range_m=6.0)


def test_sightings_merge_by_label_and_place_and_are_shared_by_a_site() -> None:
    now = [100.0]
    memory = ObjectMemory(sites={"far": "other"}, clock=lambda: now[0])
    sofa, _ = memory.observe("bot1", "Sofa", Point3(x=2.0, y=1.0), description="grey sofa")
    now[0] = 160.0
    again, _ = memory.observe("bot2", "sofa", Point3(x=2.3, y=1.2))
    assert again.object_id == sofa.object_id and again.robot == "bot2"
    assert again.description == "grey sofa" and again.seen_at == 160.0
    now[0] = 200.0
    other, _ = memory.observe("bot1", "sofa", Point3(x=6.0, y=1.0))
    assert other.object_id != sofa.object_id
    memory.observe("far", "sofa", Point3(x=2.0, y=1.0))  # another site: its own objects
    assert [o.object_id for o in memory.objects("bot1")] == [other.object_id, sofa.object_id]
    assert len(memory.objects("far")) == 1 and len(memory.objects()) == 3
    assert [o.label for o in memory.labels("bot1")] == ["sofa"]
    assert memory.nearest("bot2", Point3(x=5.0, y=1.0), 1)[0].object_id == other.object_id
    assert same_label(" TV  set", "tv set")


def test_the_oldest_sightings_make_room() -> None:
    memory = ObjectMemory(max_objects=2)
    first, _ = memory.observe("bot1", "a", Point3(x=0.0, y=0.0), seen_at=1.0)
    memory.observe("bot1", "b", Point3(x=5.0, y=0.0), seen_at=2.0)
    _, dropped = memory.observe("bot1", "c", Point3(x=9.0, y=0.0), seen_at=3.0)
    assert dropped == [first.object_id]
    assert {o.label for o in memory.objects("bot1")} == {"b", "c"}


def test_an_object_looked_at_and_not_seen_is_forgotten() -> None:
    memory = ObjectMemory()
    ahead, _ = memory.observe("bot1", "chair", Point3(x=3.0, y=0.0), seen_at=10.0)
    behind, _ = memory.observe("bot1", "chair", Point3(x=-3.0, y=0.0), seen_at=10.0)
    memory.observe("bot1", "sofa", Point3(x=3.0, y=0.3), seen_at=10.0)
    camera = _camera()
    assert memory.contradicted("bot1", "chair", camera, K, max_range_m=6.0, before=5.0) == []
    gone = memory.contradicted("bot1", "chair", camera, K, max_range_m=6.0, before=20.0)
    assert gone == [ahead.object_id]
    assert {o.object_id for o in memory.objects("bot1") if o.label == "chair"} == {behind.object_id}


def test_an_approach_goal_stops_short_and_faces_the_object() -> None:
    goal = approach_goal((0.0, 0.0), Point3(x=3.0, y=4.0), 1.0, "map")
    assert (goal.position.x, goal.position.y) == (pytest.approx(2.4), pytest.approx(3.2))
    assert goal.yaw == pytest.approx(math.atan2(4.0, 3.0))
    assert approach_goal((3.0, 4.0), Point3(x=3.2, y=4.0), 1.0, "map").position.x == 3.0


def test_ago_says_it_in_words() -> None:
    assert (ago(5), ago(61), ago(150), ago(7200), ago(90000)) == (
        "just now",
        "1 minute ago",
        "2 minutes ago",
        "2 hours ago",
        "1 day ago",
    )
