"""A coordinator restarted on the same journal file: records answer again, nothing is left open.

The first coordinator either closes cleanly or is "killed": then the journal is left as a
killed coordinator leaves it (written through the real journal, never closed by the service),
and a new ``CoordinatorService`` starts on it over the in-memory bus.
"""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

import coordinator.adapters.service as service_module
from coordinator.adapters.journal import RequestJournal
from coordinator.adapters.robot import RobotLink
from coordinator.config import CoordinatorSettings
from coordinator.core.book import BusyPolicy, RequestBook
from coordinator.core.lifecycle import RequestRun
from shared import keys
from shared.action import goal_id_text, new_goal_id
from shared.bus import Bus, BusError, query_model
from shared.messages import (
    BBox,
    Detection,
    ErrorCode,
    GoalEstimate,
    GroundingMethod,
    NavGoal,
    NavOutcome,
    NavResult,
    Point3,
    RequestEvent,
    RequestRecord,
    RequestStage,
    RobotStatus,
)
from tooling.procs import wait_until

S = RequestStage
ROBOT = "bot1"
TEXT = "I need to send a letter"
WAIT_S = 5.0
BOX = Detection(label="mailbox", bbox=BBox(x_min=0, y_min=0, x_max=8, y_max=8))
ESTIMATE = GoalEstimate(
    target=Point3(x=3.0, y=3.1, z=0.3),
    goal=NavGoal(position=Point3(x=3.0, y=3.1)),
    depth_m=2.0,
    pixel=(4.0, 4.0),
    standoff_m=0.0,
    method=GroundingMethod.ROBUST,
)


def record(world, request_id: str) -> RequestRecord:
    return query_model(
        world.bus, keys.request(ROBOT, request_id), RequestRecord, timeout=WAIT_S, service="c"
    )


def listing(world) -> list[str]:
    replies = world.bus.query(keys.request(ROBOT, keys.ANY), timeout=WAIT_S)
    return [RequestRecord.model_validate_json(r.payload).request_id for r in replies]


class KilledCoordinator:
    """Requests journaled as a coordinator does, then left as it was killed: nothing ended."""

    def __init__(self, path: Path) -> None:
        self.journal = RequestJournal(path, max_per_robot=200, max_age_s=3600.0)
        self.book = RequestBook(ROBOT, journal_size=200, policy=BusyPolicy.PREEMPT)
        self.book.restore([], self.journal)

    def _publish(self, event: RequestEvent) -> None:
        self.journal.append([event])  # as the publisher does, before the put

    def open(self, request_id: str, upto: RequestStage, *, navigate: bool = True) -> RequestRun:
        run = RequestRun(
            robot=ROBOT, request_id=request_id, text=TEXT, publish=self._publish, navigate=navigate
        )
        self.book.open(run)
        for stage in (S.CAPTURING, S.LOCATING, S.GROUNDING, S.NAVIGATING):
            if run.stage is upto:
                break
            detection = BOX if stage is S.GROUNDING else None
            goal = ESTIMATE if stage is S.NAVIGATING else None
            assert run.advance(stage, f"now {stage}", detection=detection, goal=goal)
        return run

    def killed(self) -> None:
        # The process is gone: only what was committed remains (WAL and all).
        self.journal.close()


class ResumeRecorder:
    """Stands in for the RequestPipeline: records which runs a restart hands it to follow."""

    instances: list[ResumeRecorder] = []

    def __init__(self, bus: Bus, settings: CoordinatorSettings, memory: object) -> None:
        self.resumed: list[tuple[str, RequestRun]] = []
        self.called = threading.Event()
        ResumeRecorder.instances.append(self)

    def run(self, link: RobotLink, run: RequestRun) -> None:
        raise AssertionError(f"no new request was submitted, yet {run.request_id} ran")

    def resume(self, link: RobotLink, run: RequestRun) -> None:
        self.resumed.append((link.name, run))
        self.called.set()


def test_records_answer_again_after_a_clean_restart(world) -> None:
    world.start()
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    world.navigator.wait_command()
    world.events.wait_stage("r1", S.NAVIGATING)
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    before = world.events.wait_terminal("r1")
    assert world.submit("second", "r2", navigate=False).accepted
    world.events.wait_terminal("r2")
    first = world.service
    assert first is not None
    first.close()

    world.start()
    one = record(world, "r1")
    assert one.events == before and one.stage is S.SUCCEEDED and one.text == TEXT
    assert one.goal_id == world.navigator.goal_ids["r1"]
    assert listing(world) == ["r1", "r2"]
    # A journaled id is still taken.
    with pytest.raises(BusError) as refused:
        world.submit(TEXT, "r1")
    assert refused.value.error.code is ErrorCode.INVALID_REQUEST
    # Nothing was published again for requests that had ended.
    assert world.events.of("r1") == before


def test_a_restart_follows_the_robots_goal_and_interrupts_the_rest(
    world, monkeypatch: pytest.MonkeyPatch
) -> None:
    killed = KilledCoordinator(world.journal_path)
    done = killed.open("done", S.NAVIGATING)
    done.attach_goal("goal-done")
    assert done.succeed("Arrived at the mailbox")
    driving = killed.open("driving", S.NAVIGATING)
    driving.attach_goal("goal-driving")
    sending = killed.open("sending", S.NAVIGATING)  # killed before Nav2's answer
    locating = killed.open("locating", S.LOCATING)
    estimating = killed.open("estimating", S.CAPTURING, navigate=False)
    journaled = {run.request_id: run.record() for run in (done, driving, sending, locating)}
    journaled["estimating"] = estimating.record()
    killed.killed()

    ResumeRecorder.instances.clear()
    monkeypatch.setattr(service_module, "RequestPipeline", ResumeRecorder)
    world.start()
    (pipeline,) = ResumeRecorder.instances
    assert pipeline.called.wait(WAIT_S)
    # Both navigating ones may have a goal on the robot: the pipeline takes them on.
    wait_until(lambda: len(pipeline.resumed) == 2, timeout=WAIT_S, what="two resumed")
    assert [(robot, run.request_id, run.goal_id) for robot, run in pipeline.resumed] == [
        (ROBOT, "driving", "goal-driving"),
        (ROBOT, "sending", None),
    ]

    # The others ended `interrupted`, numbered on from what the journal kept, and published.
    for request_id, words in (
        ("locating", "before the robot had a goal (while locating)"),
        ("estimating", "before the robot had a goal (while capturing)"),
    ):
        (ended,) = world.events.wait_terminal(request_id)
        kept = journaled[request_id].events
        assert ended.seq == kept[-1].seq + 1
        assert ended.stage is S.FAILED and ended.error is not None
        assert ended.error.code is ErrorCode.INTERRUPTED
        assert "The coordinator restarted" in ended.message and words in ended.message
        assert record(world, request_id).events == [*kept, ended]
        world.assert_well_formed([*kept, ended])

    assert record(world, "done") == journaled["done"]
    assert record(world, "driving") == journaled["driving"]
    assert record(world, "sending") == journaled["sending"]
    assert listing(world) == ["done", "driving", "sending", "locating", "estimating"]
    status = query_model(
        world.bus, keys.robot_status(ROBOT), RobotStatus, timeout=WAIT_S, service="c"
    )
    assert status.active_request == "sending"  # the newest the robot may drive for

    # The resumed run ends as its robot says; that end is journaled too.
    (_, run), (_, sent) = pipeline.resumed
    assert run.finish_navigation(NavResult(request_id="driving", outcome=NavOutcome.SUCCEEDED))
    assert sent.finish_navigation(NavResult(request_id="sending", outcome=NavOutcome.CANCELED))
    (arrived,) = world.events.wait_terminal("driving")
    assert arrived.seq == journaled["driving"].events[-1].seq + 1
    assert world.service is not None
    world.service.close()

    # A second restart finds everything ended: nothing is resumed or ended again.
    ResumeRecorder.instances.clear()
    world.start()
    (again,) = ResumeRecorder.instances
    assert again.resumed == []
    assert [record(world, rid).stage.terminal for rid in journaled] == [True] * len(journaled)
    assert record(world, "driving").events[-1] == arrived


def test_a_restarted_coordinator_has_a_navigator_adopt_the_goal(world) -> None:
    goal_id = goal_id_text(new_goal_id())
    killed = KilledCoordinator(world.journal_path)
    driving = killed.open("driving", S.NAVIGATING)
    driving.attach_goal(goal_id)
    kept = driving.record().events
    killed.killed()

    world.start()
    command = world.navigator.wait_command()
    assert (command.request_id, command.adopt_goal_id) == ("driving", goal_id)
    world.navigator.finish("driving", NavOutcome.SUCCEEDED)
    events = world.events.wait_terminal("driving")
    assert events[-1].stage is S.SUCCEEDED
    assert events[0].seq == kept[-1].seq + 1
    world.assert_well_formed([*kept, *events])
    assert record(world, "driving").events == [*kept, *events]


def test_go_back_after_a_restart_drives_to_the_journaled_start(world) -> None:
    world.start(arrival_check=False)
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    world.navigator.wait_command()
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    world.events.wait_terminal("r1")
    assert world.service is not None
    world.service.close()

    world.start(arrival_check=False)
    world.ready()
    back = world.submit("go back", "b1")
    assert back.accepted and back.request_id == "b1"
    command = world.navigator.wait_command(1)
    assert command.request_id == "b1"
    # Where the robot stood when r1 came (the fake TF's base pose), not "no starting point".
    assert (round(command.goal.position.x, 1), round(command.goal.position.y, 1)) == (3.1, 1.0)
