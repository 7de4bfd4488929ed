"""Looking around for what is not in view, over the in-memory bus: the turns asked of the
navigator's spin keys, and a cancel while the robot turns, which waits for the robot's word."""

from __future__ import annotations

import math
import queue
import threading

from shared import keys
from shared.bus import Query, publish_model, reply_model
from shared.messages import (
    CancelReply,
    ErrorCode,
    LocateResult,
    NavigateAccepted,
    NavOutcome,
    NavResult,
    RequestStage,
    SpinCommand,
    decode,
)

ROBOT = "bot1"


class FakeSpin:
    """The navigator's spin keys: each turn ends when the test says so."""

    def __init__(self, world) -> None:
        self.bus = world.bus
        self.commands: queue.Queue[SpinCommand] = queue.Queue()
        self.cancels: queue.Queue[str] = queue.Queue()
        self._handles = [
            self.bus.serve(keys.spin(ROBOT), self._on_spin),
            self.bus.serve(keys.spin_cancel(ROBOT, keys.ANY), self._on_cancel),
        ]

    def _on_spin(self, query: Query) -> None:
        command = decode(SpinCommand, query.payload)
        reply_model(query, NavigateAccepted(request_id=command.request_id, accepted=True))
        self.commands.put(command)

    def _on_cancel(self, query: Query) -> None:
        request_id = query.key.rsplit("/", 2)[-2]
        reply_model(query, CancelReply(request_id=request_id, accepted=True, message="canceling"))
        self.cancels.put(request_id)

    def end(self, request_id: str, outcome: NavOutcome) -> None:
        publish_model(
            self.bus,
            keys.spin_result(ROBOT, request_id),
            NavResult(request_id=request_id, outcome=outcome),
        )

    def close(self) -> None:
        for handle in self._handles:
            handle.close()


def _not_found(world) -> None:
    world.vlm.result = LocateResult(
        found=False, target="sofa", reply="I cannot see a sofa.", model="fake", server_time_s=0.1
    )


def test_a_full_turn_in_steps_then_it_says_it_found_none(world) -> None:
    spin = FakeSpin(world)
    try:
        world.start(search_step_deg=90.0)
        _not_found(world)
        world.ready()
        assert world.submit("go to the sofa", "r1").accepted
        for turn in range(4):
            command = spin.commands.get(timeout=5)
            assert command.angle == math.pi / 2
            if turn < 3:
                # A look after each turn needs a frame taken after it.
                threading.Timer(0.05, world.ready).start()
            spin.end("r1", NavOutcome.SUCCEEDED)
        events = world.events.wait_terminal("r1")
        world.assert_well_formed(events)
        last = events[-1]
        assert last.stage is RequestStage.FAILED and last.error is not None
        assert last.error.code is ErrorCode.TARGET_NOT_FOUND
        assert last.message.startswith("I turned all the way round and found no sofa.")
        assert [e.message for e in events if "turning to look" in e.message] == [
            f"I cannot see a sofa from here; turning to look ({i}/4)" for i in range(1, 5)
        ]
    finally:
        spin.close()


def test_a_cancel_while_turning_ends_canceled_only_once_the_robot_stopped(world) -> None:
    spin = FakeSpin(world)
    try:
        world.start()
        _not_found(world)
        world.ready()
        assert world.submit("go to the sofa", "r1").accepted
        spin.commands.get(timeout=5)
        reply = world.cancel("r1")
        assert reply.accepted
        assert spin.cancels.get(timeout=5) == "r1"
        assert not world.events.of("r1")[-1].stage.terminal  # the robot has not said it stopped
        spin.end("r1", NavOutcome.CANCELED)
        events = world.events.wait_terminal("r1")
        world.assert_well_formed(events)
        assert events[-1].stage is RequestStage.CANCELED
        assert events[-1].result is not None and events[-1].result.outcome is NavOutcome.CANCELED
    finally:
        spin.close()


def test_a_turn_the_navigator_never_answers_may_be_turning_and_says_so(world) -> None:
    # The navigator is there (its token) but its spin answer never comes: it may have sent the
    # turn before it stalled, so the request must not end as if the robot stood still.
    token = world.bus.declare_token(keys.alive("navigator", "stalled-1"))
    stalled = threading.Event()
    handle = world.bus.serve(keys.spin(ROBOT), lambda _query: stalled.wait(5))
    cancels = world.bus.serve(
        keys.spin_cancel(ROBOT, keys.ANY),
        lambda query: reply_model(
            query, CancelReply(request_id="r1", accepted=False, message="no answer")
        ),
    )
    try:
        world.start(navigate_timeout_s=0.5)
        _not_found(world)
        world.ready()
        assert world.submit("go to the sofa", "r1").accepted
        events = world.events.wait_terminal("r1")
        world.assert_well_formed(events)
        last = events[-1]
        assert last.stage is RequestStage.FAILED and last.error is not None
        assert last.error.code is ErrorCode.STOP_UNCONFIRMED
        assert "may be turning" in last.error.message
    finally:
        stalled.set()
        for closeable in (cancels, handle, token):
            closeable.close()
