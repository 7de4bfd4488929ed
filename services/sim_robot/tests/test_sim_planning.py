"""Planning off the motion thread: /tf, state, feedback and status keep flowing while a path is
computed, and a plan for a goal that was canceled or preempted meanwhile is never followed.

On the in-memory bus with the real planner held at a gate (a plan exactly as slow as the test
wants), then on a real router with a real multi-second plan across the Exp. 1 street.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence

import pytest

from shared.bus import Bus, Sample
from shared.memory_bus import InMemoryBus
from shared.messages import Pose2D, SimRobotState, decode
from shared.ros.codec import (
    CANCEL_GOAL_REQUEST,
    CANCEL_GOAL_RESPONSE,
    GOAL_STATUS_ARRAY,
    NTP_FEEDBACK_MESSAGE,
    NTP_SEND_GOAL_REQUEST,
    NTP_SEND_GOAL_RESPONSE,
    TF_MESSAGE,
    RosCodec,
)
from shared.ros.codes import GoalStatus
from shared.ros.convert import pose_stamped, transforms_from_tf
from shared.settings import RobotConfig, ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.adapters.robot_node import RobotNode, RobotNodeConfig
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.clock import SimClock
from sim_robot.core.goals import NavParams
from sim_robot.core.mapping import MapParams, OccupancyMap, build_map
from sim_robot.core.planner import Circle, CostParams, Path, Planner
from sim_robot.core.world import Pose, load_world

codec = RosCodec()
TF_RATE = 20.0
WAIT = 10.0


class GatedPlanner(Planner):
    """The real planner behind a gate: each plan waits until the test opens it."""

    def __init__(self, grid: OccupancyMap, params: CostParams) -> None:
        super().__init__(grid, params)
        self.gate = threading.Event()
        self.entered = threading.Event()
        self.goals: list[tuple[float, float]] = []

    def plan(
        self,
        start: tuple[float, float],
        goal: tuple[float, float],
        obstacles: Sequence[Circle] = (),
        *,
        canceled: Callable[[], bool] | None = None,
    ) -> Path:
        self.goals.append(goal)
        self.entered.set()
        if not self.gate.wait(WAIT):
            raise AssertionError("the test never opened the planner's gate")
        return super().plan(start, goal, obstacles, canceled=canceled)


class Recorder:
    """Every sample of some keys with its arrival time; bounded waits on them."""

    def __init__(self, bus: Bus, keys: list[str]) -> None:
        self.samples: dict[str, list[tuple[float, bytes]]] = {k: [] for k in keys}
        self._cond = threading.Condition()
        self._handles = [bus.subscribe(k, self._on) for k in keys]

    def _on(self, sample: Sample) -> None:
        with self._cond:
            self.samples[sample.key].append((time.monotonic(), sample.payload))
            self._cond.notify_all()

    def wait(self, predicate: Callable[[], bool], timeout: float = WAIT) -> None:
        with self._cond:
            assert self._cond.wait_for(predicate, timeout), "timed out"

    def since(self, key: str, t0: float) -> list[tuple[float, bytes]]:
        with self._cond:
            return [(t, p) for t, p in self.samples[key] if t >= t0]

    def close(self) -> None:
        for handle in self._handles:
            handle.close()


def _base(payload: bytes) -> tuple[float, float]:
    (_, base) = transforms_from_tf(codec.decode(payload, TF_MESSAGE))[1]
    return float(base.translation.x), float(base.translation.y)


def _send_goal(bus: Bus, node: RobotNode, x: float, y: float) -> bytes:
    gid = uuid.uuid4().bytes
    request = codec.build(
        NTP_SEND_GOAL_REQUEST,
        {
            "goal_id": {"uuid": list(gid)},
            "goal": {"pose": pose_stamped(Pose2D(x=x, y=y), {}), "behavior_tree": ""},
        },
    )
    (reply,) = bus.query(node.action.send_goal, codec.encode(request), timeout=5.0)
    assert codec.decode(reply.payload, NTP_SEND_GOAL_RESPONSE).accepted
    return gid


def _cancel(bus: Bus, node: RobotNode, gid: bytes) -> None:
    request = codec.build(
        CANCEL_GOAL_REQUEST, {"goal_info": {"goal_id": {"uuid": list(gid)}, "stamp": {}}}
    )
    (reply,) = bus.query(node.action.cancel_goal, codec.encode(request), timeout=5.0)
    assert codec.decode(reply.payload, CANCEL_GOAL_RESPONSE).return_code == 0


def _wait_status(node: RobotNode, gid: bytes, status: GoalStatus) -> None:
    with node._cond:
        assert node._cond.wait_for(lambda: node.nav.goal(gid).status == status, timeout=WAIT), (
            node.nav.goal(gid)
        )


def _gaps(times: list[float]) -> list[float]:
    return [b - a for a, b in zip(times, times[1:], strict=False)]


@pytest.fixture
def gated() -> Iterator[tuple[InMemoryBus, RobotNode, GatedPlanner]]:
    world = load_world("exp2_person_mailbox")
    nav = NavParams()
    start = Pose2D(x=world.robot.start.x, y=world.robot.start.y, yaw=world.robot.start.yaw)
    grid = build_map(
        world, MapParams(), reach=nav.inflation_radius + 0.05, include=[(start.x, start.y)]
    )
    planner = GatedPlanner(grid, nav.cost_params())
    bus = InMemoryBus()
    config = RobotNodeConfig(
        robot=RobotConfig(name="bot1"),
        world=world,
        start=start,
        grid=grid,
        clock=SimClock(10.0),
        nav=nav,
        frame_rate=1.0,
        tf_rate=TF_RATE,
    )
    node = RobotNode(bus, config, planner=planner)
    node.start()
    try:
        yield bus, node, planner
    finally:
        planner.gate.set()
        node.close()
        bus.close()


def test_tf_state_and_feedback_keep_flowing_while_a_plan_is_under_way(
    gated: tuple[InMemoryBus, RobotNode, GatedPlanner],
) -> None:
    bus, node, planner = gated
    feedback_key, status_key = node.action.feedback, node.action.status
    rec = Recorder(bus, [node.tf_key, node.state_key, feedback_key, status_key])
    try:
        start = node.nav.pose
        gid = _send_goal(bus, node, start.x + 2.0, start.y - 2.0)
        assert planner.entered.wait(WAIT)
        t0 = time.monotonic()
        rec.wait(lambda: len(rec.since(node.tf_key, t0)) >= 20)
        tf = rec.since(node.tf_key, t0)
        # While the planner holds the gate: /tf on time, the robot still, the goal EXECUTING.
        assert max(_gaps([t for t, _ in tf])) < 5.0 / TF_RATE
        assert {_base(p) for _, p in tf} == {(start.x, start.y)}
        states = [decode(SimRobotState, p) for _, p in rec.since(node.state_key, t0)]
        assert len(states) >= 15 and {(s.pose.x, s.pose.y) for s in states} == {(start.x, start.y)}
        feedback = rec.since(feedback_key, t0)
        assert len(feedback) >= 5
        last = codec.decode(feedback[-1][1], NTP_FEEDBACK_MESSAGE)
        assert bytes(last.goal_id.uuid) == gid
        assert last.feedback.distance_remaining == pytest.approx(math.hypot(2.0, 2.0))
        (_, status) = rec.samples[status_key][-1]
        (listed,) = codec.decode(status, GOAL_STATUS_ARRAY).status_list
        assert listed.status == GoalStatus.EXECUTING
        assert planner.goals == [(start.x + 2.0, start.y - 2.0)]

        planner.gate.set()
        _wait_status(node, gid, GoalStatus.SUCCEEDED)
        final = node.nav.pose
        assert math.hypot(final.x - start.x - 2.0, final.y - start.y + 2.0) <= 0.25
    finally:
        rec.close()


def test_plans_for_canceled_or_preempted_goals_are_never_followed(
    gated: tuple[InMemoryBus, RobotNode, GatedPlanner],
) -> None:
    bus, node, planner = gated
    start = node.nav.pose
    a = (start.x + 2.0, start.y + 2.0)
    b = (start.x - 1.0, start.y + 2.0)
    c = (start.x + 2.0, start.y - 2.0)
    first = _send_goal(bus, node, *a)
    assert planner.entered.wait(WAIT)
    # The motion thread ends the goal while its plan is still under way.
    _cancel(bus, node, first)
    _wait_status(node, first, GoalStatus.CANCELED)
    second = _send_goal(bus, node, *b)
    third = _send_goal(bus, node, *c)  # preempts the second before its plan started
    _wait_status(node, second, GoalStatus.ABORTED)
    with node._cond:
        assert node._cond.wait_for(
            lambda: (p := node.nav.awaited_plan) is not None and p.goal_id == third, timeout=WAIT
        )
    planner.gate.set()
    _wait_status(node, third, GoalStatus.SUCCEEDED)
    # The first goal's plan ran to no use (discarded), the second's never ran.
    assert planner.goals == [a, c]
    assert node.nav.goal(first).path is None and node.nav.goal(second).path is None
    final = node.nav.pose
    assert math.hypot(final.x - c[0], final.y - c[1]) <= 0.25


# A goal behind the office building across the street: A* expands ~570 000 of the street's
# 1141 × 1121 cells (1.4 s of pure Python on an idle core, more under load).
FAR_GOAL = (33.4, 15.5)


def test_tf_keeps_its_rate_through_a_long_plan_on_a_real_router(router: str) -> None:
    settings = SimSettings(
        world="exp1_bus_stop",
        robots=[RobotConfig(name="bot1"), RobotConfig(name="bot2", namespace="ns2")],
        start_poses={"bot2": Pose(x=0.06, y=2.0)},
        vlm_enabled=False,
        frame_rate=1.0,
        tf_rate=TF_RATE,
        zenoh=ZenohSettings(connect=[router]),
    )
    with (
        open_session(settings.zenoh) as sim_session,
        open_session(ZenohSettings(connect=[router])) as client_session,
    ):
        sim_bus, client = ZenohBus(sim_session), ZenohBus(client_session)
        sim = Simulator(sim_bus, load_world(settings.world), settings)
        one, two = sim.nodes
        rec = Recorder(client, [one.tf_key, two.tf_key])
        sim.start()
        try:
            rec.wait(lambda: all(rec.samples[k] for k in (one.tf_key, two.tf_key)))
            start = one.nav.pose
            gid = _send_goal(client, one, *FAR_GOAL)
            t0 = time.monotonic()
            with one._cond:
                goal = one.nav.goal(gid)
                assert one._cond.wait_for(
                    lambda: goal.path is not None or goal.status.terminal, timeout=15.0
                )
                t1 = time.monotonic()
                assert goal.status == GoalStatus.EXECUTING, goal.error_msg
                assert goal.path is not None and goal.path.length > 30.0
            assert t1 - t0 > 0.5, "the plan was too quick to show anything"
            # The robot held still meanwhile.
            assert {_base(p) for t, p in rec.since(one.tf_key, t0) if t <= t1} == {
                (start.x, start.y)
            }
            # Both robots' /tf flow while the planner works. A planner that held the robots'
            # loop would leave one gap as long as the plan; a loaded machine's scheduler leaves
            # gaps of a few periods (0.39 s seen at load 12), which is not what this looks for.
            bound = max(5.0 / TF_RATE, 0.5 * (t1 - t0))
            for key in (one.tf_key, two.tf_key):
                times = [t for t, _ in rec.since(key, t0) if t <= t1]
                assert len(times) >= 0.5 * TF_RATE * (t1 - t0), (key, len(times), t1 - t0)
                assert max(_gaps(times)) < bound, (key, max(_gaps(times)), bound)
            _cancel(client, one, gid)
            _wait_status(one, gid, GoalStatus.CANCELED)
        finally:
            rec.close()
            sim.close()
            client.close()
            sim_bus.close()
