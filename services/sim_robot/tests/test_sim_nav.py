"""NavigateToPose state machine: planning (inline and deferred), path following, recoveries,
timing, feedback, cancel, preemption, bad goals — on small worlds, in simulated time only."""

from __future__ import annotations

import math
import re
import uuid

import pytest

from shared.messages import Pose2D
from shared.ros.codes import CancelReturn, GoalStatus, Nav2Error, SpinError
from sim_robot.core.goals import (
    ZERO_UUID,
    Action,
    Feedback,
    GoalRequest,
    NavParams,
    PlanOutcome,
    PlanRequest,
    SpinRequest,
)
from sim_robot.core.mapping import MapParams, build_map
from sim_robot.core.nav import NavCore
from sim_robot.core.planner import Circle, PlanError
from sim_robot.core.world import World, parse_world

V, W, TOL, RADIUS = 0.26, 1.82, 0.25, 0.22

# A 12 × 8 m room; a 1 m crate at (3, 0) between the robot's usual start and (6, 0); a closed
# 1 m cell (walls all round) at (-3, 3) nothing can enter.
ROOM = parse_world(
    """
name: nav_test_room
walls:
  - {start: [-5, -4], end: [7, -4]}
  - {start: [7, -4], end: [7, 4]}
  - {start: [7, 4], end: [-5, 4]}
  - {start: [-5, 4], end: [-5, -4]}
  - {start: [-3.6, 2.4], end: [-2.4, 2.4]}
  - {start: [-2.4, 2.4], end: [-2.4, 3.6]}
  - {start: [-2.4, 3.6], end: [-3.6, 3.6]}
  - {start: [-3.6, 3.6], end: [-3.6, 2.4]}
objects:
  - {label: crate, shape: box, size: [1.0, 1.0, 0.5], pose: {x: 3.0, y: 0.0}}
  - {label: lamp, shape: box, size: [0.4, 0.4, 0.3], z: 2.5, pose: {x: 1.0, y: -2.0}}
"""
)


def _id() -> bytes:
    return uuid.uuid4().bytes


def _core(
    x: float = 0.0,
    y: float = 0.0,
    yaw: float = 0.0,
    world: World = ROOM,
    *,
    defer_plans: bool = False,
    **params: float,
) -> NavCore:
    nav = NavParams(**params)
    grid = build_map(world, MapParams(), reach=nav.inflation_radius + 0.05, include=[(x, y)])
    return NavCore(Pose2D(x=x, y=y, yaw=yaw), grid, nav, defer_plans=defer_plans)


def _solve(core: NavCore, request: PlanRequest) -> PlanOutcome:
    """Plan ``request`` as the adapter's planner worker does."""
    try:
        return core.planner.plan(request.start, request.goal, request.obstacles)
    except PlanError as exc:
        return exc


def _run_deferred(core: NavCore, goal_id: bytes, dt: float = 0.1, limit: float = 300.0) -> int:
    """Run a goal to its end, planning each awaited request after one step; return the plans."""
    plans = 0
    while not core.goal(goal_id).status.terminal:
        assert core.clock < limit, "goal did not finish"
        core.step(dt)
        request = core.awaited_plan
        if request is not None:
            assert core.finish_plan(request, _solve(core, request))
            plans += 1
    return plans


def _run(core: NavCore, goal_id: bytes, dt: float = 0.1, limit: float = 300.0) -> list[Feedback]:
    feedback = []
    while not core.goal(goal_id).status.terminal:
        assert core.clock < limit, "goal did not finish"
        core.step(dt)
        fb = core.feedback()
        if fb is not None:
            feedback.append(fb)
    return feedback


def test_reaches_a_goal_5_m_ahead_in_the_expected_time() -> None:
    core = _core(y=2.0)
    gid = _id()
    assert core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    assert core.goal(gid).status == GoalStatus.EXECUTING
    _run(core, gid, dt=0.05)
    goal = core.goal(gid)
    assert goal.status == GoalStatus.SUCCEEDED
    assert (goal.error_code, goal.error_msg) == (Nav2Error.NONE, "")
    remaining = math.hypot(5.0 - core.x, 2.0 - core.y)
    assert TOL - V * 0.05 - 1e-9 <= remaining <= TOL
    assert core.clock == pytest.approx((5.0 - TOL) / V, abs=0.15)
    assert core.active is None


def test_turns_in_place_first_then_drives() -> None:
    core = _core()
    gid = _id()
    core.send_goal(gid, GoalRequest("map", -3.0, -2.0), stamp=1.0)
    core.step(0.5)
    assert (core.x, core.y) == (0.0, 0.0)  # the path is behind: turning on the spot
    assert abs(core.yaw) == pytest.approx(W * 0.5)
    _run(core, gid)
    assert core.goal(gid).status == GoalStatus.SUCCEEDED
    assert math.hypot(-3.0 - core.x, -2.0 - core.y) <= TOL
    heading = abs(math.atan2(-2.0, -3.0))
    # Rotate until the path is within 45° ahead, then arc onto it: a little over the straight
    # line at 0.26 m/s.
    straight = (heading - 0.785) / W + (math.hypot(3.0, 2.0) - TOL) / V
    assert straight - 0.2 <= core.clock <= straight + 2.0


def test_turns_to_the_goal_orientation_when_it_has_one() -> None:
    core = _core()
    gid = _id()
    yaw = math.pi / 2
    request = GoalRequest("map", 2.0, 0.0, qz=math.sin(yaw / 2), qw=math.cos(yaw / 2))
    core.send_goal(gid, request, stamp=1.0)
    _run(core, gid)
    assert core.goal(gid).status == GoalStatus.SUCCEEDED
    assert core.yaw == pytest.approx(yaw, abs=1e-3)
    # An all-zero quaternion (what an unset message holds) means "any heading": no final turn.
    gid2 = _id()
    core.send_goal(gid2, GoalRequest("map", 0.5, 2.0, qw=0.0), stamp=2.0)
    _run(core, gid2)
    assert core.goal(gid2).status == GoalStatus.SUCCEEDED
    assert abs(core.yaw - yaw) > 0.05


def test_drives_around_an_obstacle_keeping_clear_of_it() -> None:
    core = _core()
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 6.0, 0.0), stamp=1.0)
    closest = math.inf
    while not core.goal(gid).status.terminal:
        assert core.clock < 120
        core.step(0.05)
        # Distance from the robot's centre to the 1 m crate's outline.
        dx, dy = max(abs(core.x - 3.0) - 0.5, 0.0), max(abs(core.y) - 0.5, 0.0)
        closest = min(closest, math.hypot(dx, dy))
    goal = core.goal(gid)
    assert goal.status == GoalStatus.SUCCEEDED, goal.error_msg
    assert math.hypot(6.0 - core.x, core.y) <= TOL
    assert closest > RADIUS  # never touched the crate
    assert goal.path is not None and 6.2 < goal.path.length < 8.0  # around, not through


def test_feedback_has_every_nav2_field_along_the_path() -> None:
    core = _core()
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 6.0, 0.0), stamp=1.0)
    samples = []
    for _ in range(40):
        core.step(0.1)
        fb = core.feedback()
        assert fb is not None and fb.goal_id == gid
        samples.append((fb, core.clock, core.x, core.y))
    length = core.goal(gid).path.length
    for fb, clock, x, y in samples:
        assert fb.number_of_recoveries == 0
        assert fb.navigation_time == pytest.approx(clock)
        assert (fb.current_pose.x, fb.current_pose.y) == (x, y)
        assert fb.current_pose.frame_id == "map"
        # Along the path around the crate, not the straight line (6 m at the start).
        assert fb.distance_remaining <= length
        assert fb.distance_remaining > math.hypot(6.0 - x, y) - 0.05
        assert fb.estimated_time_remaining == pytest.approx((fb.distance_remaining - TOL) / V)
    assert samples[0][0].distance_remaining == pytest.approx(length, abs=0.1)
    assert samples[-1][0].distance_remaining < samples[0][0].distance_remaining - 0.5


def test_a_goal_inside_an_object_is_aborted_with_goal_occupied() -> None:
    core = _core()
    gid = _id()
    assert core.send_goal(gid, GoalRequest("map", 3.0, 0.1), stamp=1.0)
    core.step(0.05)
    goal = core.goal(gid)
    assert goal.status == GoalStatus.ABORTED
    assert goal.error_code == Nav2Error.GOAL_OCCUPIED == 206
    assert "the goal is inside the crate" in goal.error_msg
    assert (core.x, core.y) == (0.0, 0.0)
    # Next to it but closer than the robot's radius: the robot would collide there.
    near = _id()
    core.send_goal(near, GoalRequest("map", 3.65, 0.0), stamp=2.0)
    core.step(0.05)
    assert core.goal(near).error_code == Nav2Error.GOAL_OCCUPIED
    assert re.search(
        r"0\.1\d m from the crate, within the robot radius 0\.22 m", core.goal(near).error_msg
    )


def test_an_object_above_the_obstacle_height_is_not_in_the_way() -> None:
    core = _core(x=0.0, y=-2.0)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 1.0, -2.0), stamp=1.0)  # under the lamp (z 2.5 m)
    _run(core, gid)
    assert core.goal(gid).status == GoalStatus.SUCCEEDED


def test_goals_off_the_map_or_unreachable_are_aborted_with_nav2_codes() -> None:
    core = _core()
    outside = _id()
    core.send_goal(outside, GoalRequest("map", 30.0, 0.0), stamp=1.0)
    core.step(0.05)
    assert core.goal(outside).error_code == Nav2Error.GOAL_OUTSIDE_MAP == 204
    assert "outside the map" in core.goal(outside).error_msg

    # Inside the closed cell: free, but no way in. Nav2 tries its recoveries first.
    walled = _id()
    core.send_goal(walled, GoalRequest("map", -3.0, 3.0), stamp=2.0)
    feedback = _run(core, walled)
    goal = core.goal(walled)
    assert goal.status == GoalStatus.ABORTED
    assert goal.error_code == Nav2Error.NO_VALID_PATH == 208
    assert "no valid path" in goal.error_msg
    assert goal.recoveries == 6
    assert max(f.number_of_recoveries for f in feedback) == 6
    # clear, spin 1.57 rad at 1.82 rad/s, wait 5 s, back up 0.3 m at 0.15 m/s, clear, spin.
    assert 8.7 < core.clock < 10.0
    assert math.hypot(core.x, core.y) == pytest.approx(0.3, abs=0.01)  # it backed up once


def test_recoveries_can_be_turned_off() -> None:
    core = _core(max_recoveries=0)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", -3.0, 3.0), stamp=1.0)
    core.step(0.05)
    assert core.goal(gid).error_code == Nav2Error.NO_VALID_PATH
    assert core.goal(gid).recoveries == 0


def test_start_inside_an_object_is_start_occupied_but_near_one_drives_out() -> None:
    inside = _core(x=3.0, y=0.0)
    gid = _id()
    inside.send_goal(gid, GoalRequest("map", 0.0, 0.0), stamp=1.0)
    inside.step(0.05)
    assert inside.goal(gid).error_code == Nav2Error.START_OCCUPIED == 205
    assert "the start is inside the crate" in inside.goal(gid).error_msg

    # 0.1 m from the crate (within the robot radius): like NavFn, plan out of it and go.
    near = _core(x=2.4, y=0.0)
    gid = _id()
    near.send_goal(gid, GoalRequest("map", 0.0, 0.0), stamp=1.0)
    _run(near, gid)
    assert near.goal(gid).status == GoalStatus.SUCCEEDED


def test_other_robots_are_obstacles_for_planning_and_motion() -> None:
    core = _core(y=2.0)
    core.obstacles = [Circle("robot bot2", 2.5, 2.0, RADIUS)]
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    closest = math.inf
    while not core.goal(gid).status.terminal:
        assert core.clock < 120
        core.step(0.05)
        closest = min(closest, math.hypot(core.x - 2.5, core.y - 2.0))
    assert core.goal(gid).status == GoalStatus.SUCCEEDED
    assert closest > 2 * RADIUS

    # A goal on top of the other robot is occupied, and says by whom.
    gid = _id()
    core.obstacles = [Circle("robot bot2", 1.0, 2.0, RADIUS)]
    core.send_goal(gid, GoalRequest("map", 1.0, 2.0), stamp=2.0)
    core.step(0.05)
    assert core.goal(gid).error_code == Nav2Error.GOAL_OCCUPIED
    assert "inside the robot bot2" in core.goal(gid).error_msg


def test_a_robot_that_appears_on_the_path_makes_it_replan() -> None:
    core = _core(y=2.0)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(1.0)
    assert core.goal(gid).path is not None and abs(core.y - 2.0) < 1e-6
    core.obstacles = [Circle("robot bot2", 2.5, 2.0, RADIUS)]
    closest = math.inf
    while not core.goal(gid).status.terminal:
        assert core.clock < 120
        core.step(0.05)
        closest = min(closest, math.hypot(core.x - 2.5, core.y - 2.0))
    assert core.goal(gid).status == GoalStatus.SUCCEEDED
    assert closest > 2 * RADIUS


def test_a_robot_crossing_the_goal_on_the_way_is_waited_for() -> None:
    core = _core(y=2.0)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 3.0, 2.0), stamp=1.0)
    core.step(1.0)
    core.obstacles = [Circle("robot bot2", 3.0, 2.0, RADIUS)]  # now standing on the goal
    core.step(2.0)
    goal = core.goal(gid)
    assert goal.status == GoalStatus.EXECUTING and goal.recoveries >= 1
    core.obstacles = []  # it moved on
    _run(core, gid)
    assert goal.status == GoalStatus.SUCCEEDED


def test_a_robot_blocked_without_replanning_fails_to_make_progress() -> None:
    core = _core(y=2.0, replan_period=1e9, max_recoveries=0)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(0.5)
    core.obstacles = [Circle("robot bot2", core.x + 0.5, 2.0, RADIUS)]
    _run(core, gid)
    goal = core.goal(gid)
    assert goal.error_code == Nav2Error.FAILED_TO_MAKE_PROGRESS == 105
    assert math.hypot(core.x - core.obstacles[0].x, core.y - 2.0) >= 2 * RADIUS - 1e-9
    assert 10.0 < core.clock < 11.0


def test_cancel_stops_the_robot() -> None:
    core = _core(y=2.0)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(2.0)
    version = core.status_version
    response = core.cancel(gid, 0.0)
    assert response.return_code == CancelReturn.ERROR_NONE
    assert response.goals_canceling == [(gid, 1.0)]
    assert core.goal(gid).status == GoalStatus.CANCELING
    assert core.status_version > version
    core.step(0.05)
    assert core.goal(gid).status == GoalStatus.CANCELED
    assert core.feedback() is None
    stopped = core.x
    core.step(1.0)
    assert core.x == stopped == pytest.approx(2.0 * V, abs=0.02)
    assert core.cancel(gid, 0.0).return_code == CancelReturn.ERROR_GOAL_TERMINATED
    assert core.cancel(_id(), 0.0).return_code == CancelReturn.ERROR_UNKNOWN_GOAL_ID


def test_cancel_all_and_by_stamp() -> None:
    core = _core()
    a = _id()
    core.send_goal(a, GoalRequest("map", 5.0, 2.0), stamp=10.0)
    response = core.cancel(ZERO_UUID, 5.0)  # only goals accepted at or before t = 5
    assert response.return_code == CancelReturn.ERROR_NONE and response.goals_canceling == []
    response = core.cancel(ZERO_UUID, 10.0)
    assert [g for g, _ in response.goals_canceling] == [a]
    core.step(0.1)
    b = _id()
    core.send_goal(b, GoalRequest("map", 5.0, 2.0), stamp=20.0)
    response = core.cancel(ZERO_UUID, 0.0)  # zero id, zero stamp: everything
    assert [g for g, _ in response.goals_canceling] == [b]


def test_new_goal_preempts_the_current_one() -> None:
    core = _core()
    old, new = _id(), _id()
    core.send_goal(old, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(1.0)
    assert core.send_goal(new, GoalRequest("map", 0.5, 1.0), stamp=2.0)
    preempted = core.goal(old)
    assert preempted.status == GoalStatus.ABORTED
    assert preempted.error_code == Nav2Error.NONE  # Nav2 aborts it with an empty result
    assert new.hex() in preempted.error_msg
    assert core.active is core.goal(new)
    _run(core, new)
    assert core.goal(new).status == GoalStatus.SUCCEEDED
    assert [g.goal_id for g in core.statuses()] == [old, new]


def test_goals_outside_the_map_frame_are_aborted_clearly() -> None:
    core = _core()
    gid = _id()
    assert core.send_goal(gid, GoalRequest("odom", 1.0, 0.0), stamp=1.0)
    goal = core.goal(gid)
    assert goal.status == GoalStatus.ABORTED
    assert goal.error_code == Nav2Error.TF_ERROR
    assert "'odom'" in goal.error_msg and "'map'" in goal.error_msg
    bad = _id()
    core.send_goal(bad, GoalRequest("map", math.nan, 0.0), stamp=2.0)
    assert core.goal(bad).error_code == Nav2Error.UNKNOWN
    for frame in ("", "/map"):
        ok = _id()
        core.send_goal(ok, GoalRequest(frame, 1.0, 0.0), stamp=3.0)
        assert core.goal(ok).status == GoalStatus.EXECUTING
        _run(core, ok)
        assert core.goal(ok).status == GoalStatus.SUCCEEDED


def test_duplicate_or_malformed_goal_ids_are_rejected() -> None:
    core = _core()
    gid = _id()
    assert core.send_goal(gid, GoalRequest("map", 1.0, 0.0), stamp=1.0)
    assert not core.send_goal(gid, GoalRequest("map", 2.0, 0.0), stamp=2.0)
    assert not core.send_goal(b"short", GoalRequest("map", 2.0, 0.0), stamp=2.0)
    assert core.goal(gid).request.x == 1.0


def test_placing_the_robot_aborts_its_goal_and_refuses_bad_poses() -> None:
    core = _core()
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(0.5)
    assert core.place(Pose2D(x=-1.0, y=-1.0, yaw=1.0)) is None
    assert (core.x, core.y, core.yaw) == (-1.0, -1.0, 1.0)
    assert core.goal(gid).status == GoalStatus.ABORTED
    assert "placed at (-1.00, -1.00)" in core.goal(gid).error_msg
    assert "inside the crate" in (core.place(Pose2D(x=3.0, y=0.0)) or "")
    assert "outside the map" in (core.place(Pose2D(x=50.0, y=0.0)) or "")
    assert "non-finite" in (core.place(Pose2D(x=math.inf, y=0.0)) or "")
    assert (core.x, core.y) == (-1.0, -1.0)


def test_ended_goals_expire_and_shutdown_aborts() -> None:
    core = _core(retention=1.0)
    done = _id()
    core.send_goal(done, GoalRequest("map", 0.1, 0.0), stamp=1.0)
    core.step(0.1)
    assert core.goal(done).status == GoalStatus.SUCCEEDED
    core.step(1.5)
    assert core.goal(done) is None
    running = _id()
    core.send_goal(running, GoalRequest("map", 5.0, 2.0), stamp=2.0)
    core.abort_all("shutting down")
    assert core.goal(running).status == GoalStatus.ABORTED
    assert core.goal(running).error_msg == "shutting down"
    with pytest.raises(ValueError):
        core.step(-1.0)


# ------------------------------------------------------------ deferred planning


def test_a_deferred_plan_holds_the_robot_still_while_the_goal_keeps_executing() -> None:
    core = _core(y=2.0, defer_plans=True)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    assert core.awaited_plan is None  # asked for by the first control step
    core.step(0.05)
    request = core.awaited_plan
    assert request is not None
    assert (request.goal_id, request.start, request.goal) == (gid, (0.0, 2.0), (5.0, 2.0))
    # The planner takes 30 simulated seconds, three times the progress timeout.
    for _ in range(600):
        core.step(0.05)
        assert core.awaited_plan is request  # asked for once
        assert (core.x, core.y, core.yaw) == (0.0, 2.0, 0.0)
        fb = core.feedback()
        assert fb is not None and fb.distance_remaining == pytest.approx(5.0)
    goal = core.goal(gid)
    assert goal.status == GoalStatus.EXECUTING and goal.path is None
    assert fb.navigation_time == pytest.approx(30.05)
    assert core.finish_plan(request, _solve(core, request))
    assert core.awaited_plan is None and goal.path is not None
    assert not core.finish_plan(request, _solve(core, request))  # delivered once
    started = core.clock
    _run_deferred(core, gid, dt=0.05)
    # Waiting for the path is not a failure to make progress.
    assert goal.status == GoalStatus.SUCCEEDED and goal.recoveries == 0
    assert core.clock - started == pytest.approx((5.0 - TOL) / V, abs=0.15)


def test_a_plan_that_never_comes_fails_the_goal_after_the_plan_timeout() -> None:
    core = _core(y=2.0, defer_plans=True, plan_timeout=2.0, max_recoveries=0)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(0.05)
    request = core.awaited_plan
    assert request is not None
    for _ in range(39):  # 1.95 s more: still waiting
        core.step(0.05)
    assert core.goal(gid).status == GoalStatus.EXECUTING
    for _ in range(3):
        core.step(0.05)
    goal = core.goal(gid)
    assert goal.status == GoalStatus.ABORTED and core.awaited_plan is None
    assert goal.error_code == Nav2Error.PLANNER_TIMEOUT
    assert "did not return a path within 2 s" in goal.error_msg
    assert not core.finish_plan(request, _solve(core, request))  # too late: discarded


def test_a_plan_for_a_canceled_goal_is_discarded() -> None:
    core = _core(y=2.0, defer_plans=True)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(0.05)
    request = core.awaited_plan
    assert request is not None
    core.cancel(gid, 0.0)
    assert core.awaited_plan is None  # no longer wanted: the worker may abandon it
    assert not core.finish_plan(request, _solve(core, request))
    core.step(0.05)
    assert core.goal(gid).status == GoalStatus.CANCELED
    assert core.goal(gid).path is None
    assert not core.finish_plan(request, _solve(core, request))
    core.step(1.0)
    assert (core.x, core.y) == (0.0, 2.0)


def test_a_plan_for_a_preempted_goal_is_discarded_and_the_new_goal_gets_its_own() -> None:
    core = _core(defer_plans=True)
    old, new = _id(), _id()
    core.send_goal(old, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(0.05)
    stale = core.awaited_plan
    assert stale is not None
    core.send_goal(new, GoalRequest("map", -2.0, -2.0), stamp=2.0)
    assert core.goal(old).status == GoalStatus.ABORTED
    assert not core.finish_plan(stale, _solve(core, stale))
    assert core.goal(new).path is None
    core.step(0.05)
    fresh = core.awaited_plan
    assert fresh is not None and fresh.goal_id == new and fresh.seq > stale.seq
    assert core.finish_plan(fresh, _solve(core, fresh))
    _run_deferred(core, new)
    assert core.goal(new).status == GoalStatus.SUCCEEDED
    assert math.hypot(-2.0 - core.x, -2.0 - core.y) <= TOL

    # Placing the robot ends its goal: the plan under way is stale too.
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=3.0)
    core.step(0.05)
    request = core.awaited_plan
    assert request is not None
    assert core.place(Pose2D(x=0.0, y=0.0)) is None
    assert not core.finish_plan(request, _solve(core, request))


def test_deferred_plan_failures_end_goals_with_the_same_codes_and_messages() -> None:
    for target in ((3.0, 0.1), (3.65, 0.0), (30.0, 0.0)):
        ended = []
        for defer in (False, True):
            core = _core(defer_plans=defer)
            gid = _id()
            core.send_goal(gid, GoalRequest("map", *target), stamp=1.0)
            plans = _run_deferred(core, gid)
            assert plans == (1 if defer else 0)
            g = core.goal(gid)
            ended.append((g.status, g.error_code, g.error_msg, core.clock))
        assert ended[0] == ended[1]
        assert ended[0][1] in (Nav2Error.GOAL_OCCUPIED, Nav2Error.GOAL_OUTSIDE_MAP)

    # No way in: every recovery's re-plan is a deferred request of its own.
    core = _core(defer_plans=True)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", -3.0, 3.0), stamp=1.0)
    assert _run_deferred(core, gid) == 7  # the first plan and one after each recovery
    goal = core.goal(gid)
    assert (goal.status, goal.error_code, goal.recoveries) == (
        GoalStatus.ABORTED,
        Nav2Error.NO_VALID_PATH,
        6,
    )
    assert "no valid path" in goal.error_msg


def test_a_blocked_path_is_replanned_through_a_deferred_request() -> None:
    core = _core(y=2.0, defer_plans=True)
    gid = _id()
    core.send_goal(gid, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(0.05)
    first = core.awaited_plan
    assert first is not None and core.finish_plan(first, _solve(core, first))
    core.step(1.5)  # past the replan period
    assert core.goal(gid).status == GoalStatus.EXECUTING and core.x > 0.2
    other = Circle("robot bot2", 2.5, 2.0, RADIUS)
    core.obstacles = [other]
    core.step(0.05)
    request = core.awaited_plan
    assert request is not None and request.obstacles == (other,)
    held = (core.x, core.y, core.yaw)
    core.step(0.5)
    assert (core.x, core.y, core.yaw) == held
    assert core.finish_plan(request, _solve(core, request))
    closest = math.inf
    while not core.goal(gid).status.terminal:
        assert core.clock < 120
        core.step(0.05)
        assert core.awaited_plan is None  # the new path goes round it
        closest = min(closest, math.hypot(core.x - 2.5, core.y - 2.0))
    assert core.goal(gid).status == GoalStatus.SUCCEEDED
    assert closest > 2 * RADIUS


# ---- Spin (Nav2's behavior server action)


def test_spin_turns_by_the_signed_angle_with_feedback_and_stops_on_it() -> None:
    core = _core(yaw=0.5)
    gid = _id()
    assert core.send_goal(gid, SpinRequest(target_yaw=-math.pi / 2), stamp=1.0)
    assert [g.goal_id for g in core.statuses(Action.SPIN)] == [gid]
    assert core.statuses(Action.NAVIGATE) == []
    core.step(0.5)
    fed = core.spin_feedback()
    assert fed is not None and fed[0] == gid and 0.2 < fed[1] < math.pi / 2
    assert core.feedback() is None  # not a NavigateToPose goal
    core.step(3.0)
    goal = core.goal(gid)
    assert goal is not None and goal.status == GoalStatus.SUCCEEDED
    assert (goal.error_code, goal.turned) == (SpinError.NONE, pytest.approx(math.pi / 2))
    assert core.yaw == pytest.approx(0.5 - math.pi / 2)
    assert (core.x, core.y) == (0.0, 0.0)
    # Nav2's profile: never faster than max_rotational_vel, so a quarter turn takes > 1.57 s.
    assert goal.ended_at is not None and goal.ended_at - goal.started_at > math.pi / 2 / 1.0


def test_spin_full_turn_and_time_allowance() -> None:
    core = _core()
    gid = _id()
    core.send_goal(gid, SpinRequest(target_yaw=2 * math.pi), stamp=1.0)
    core.step(10.0)
    assert core.goal(gid).status == GoalStatus.SUCCEEDED
    assert core.yaw == pytest.approx(0.0, abs=1e-6)
    late = _id()
    core.send_goal(late, SpinRequest(target_yaw=3.0, time_allowance=1.0), stamp=2.0)
    core.step(2.0)
    goal = core.goal(late)
    assert goal is not None and goal.status == GoalStatus.ABORTED
    assert goal.error_code == SpinError.TIMEOUT == 701
    assert 0.5 < goal.turned < 3.0


def test_spin_cancel_and_preemption_across_actions() -> None:
    core = _core()
    drive, spin = _id(), _id()
    core.send_goal(drive, GoalRequest("map", 5.0, 2.0), stamp=1.0)
    core.step(0.5)
    core.send_goal(spin, SpinRequest(target_yaw=1.0), stamp=2.0)
    assert core.goal(drive).status == GoalStatus.ABORTED
    assert core.goal(drive).error_msg == f"preempted by spin goal {spin.hex()}"
    # A cancel names one action's goals only.
    assert core.cancel(spin, 0.0).return_code == CancelReturn.ERROR_UNKNOWN_GOAL_ID
    assert core.cancel(ZERO_UUID, 0.0).goals_canceling == []
    reply = core.cancel(spin, 0.0, Action.SPIN)
    assert reply.return_code == CancelReturn.ERROR_NONE
    core.step(0.05)
    assert core.goal(spin).status == GoalStatus.CANCELED
    assert core.active is None
    bad = _id()
    core.send_goal(bad, SpinRequest(target_yaw=math.nan), stamp=3.0)
    assert core.goal(bad).status == GoalStatus.ABORTED
    assert core.goal(bad).error_code == SpinError.UNKNOWN
