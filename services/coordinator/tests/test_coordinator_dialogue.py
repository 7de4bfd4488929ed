"""Words that are not destinations, questions and their answers, the look on arrival — the
coordinator with fake services on an in-memory bus."""

from __future__ import annotations

from services.coordinator.tests.conftest import LARGE_BOX, SMALL_BOX, World
from shared import keys
from shared.bus import Query, reply_model
from shared.messages import (
    DescribeQuery,
    ErrorCode,
    Intent,
    NavOutcome,
    RequestEvent,
    SceneDescription,
    decode,
)
from shared.messages import RequestStage as S

TEXT = "I need to send a letter"


def two_mailboxes(world: World) -> None:
    """The VLM sees two mailboxes and nothing in the words picks one."""
    world.vlm.result = world.vlm.result.model_copy(update={"selected": None})


def grounding(world: World) -> RequestEvent:
    """The event that names the request's chosen detection."""
    events = world.events.wait_stage("r1", S.GROUNDING)
    return next(e for e in events if e.stage is S.GROUNDING)


def test_where_and_chat_are_answered_without_a_request(world: World) -> None:
    world.start()
    world.ready()
    where = world.submit("Where are you?", "w1")
    assert where.accepted and where.intent is Intent.WHERE
    assert where.reply is not None and "x 3.1 m, y 1.0 m" in where.reply
    hello = world.submit("hello", "h1")
    assert hello.intent is Intent.CHAT and hello.reply and hello.reply.startswith("Hello")
    stop = world.submit("stop", "s1")
    assert stop.intent is Intent.STOP and stop.reply == "I have nothing running to stop."
    assert world.vlm.calls == []
    assert world.service is not None
    assert world.service.links["bot1"].book.runs() == []


def test_stop_mid_drive_stops_that_request_and_opens_none(world: World) -> None:
    world.start(arrival_check=False)
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    world.navigator.wait_command()
    world.events.wait_stage("r1", S.NAVIGATING)
    stop = world.submit("Stop!", "s1")
    assert stop.intent is Intent.STOP and stop.request_id == "r1"
    assert stop.reply == "Stopped."
    last = world.events.wait_terminal("r1")[-1]
    assert last.stage is S.CANCELED and "stopped at the user's request" in last.message
    assert world.service is not None
    assert [r.request_id for r in world.service.links["bot1"].book.runs()] == ["r1"]
    assert len(world.vlm.calls) == 1


def test_a_stop_the_robot_does_not_confirm_says_it_may_still_move(world: World) -> None:
    world.navigator.confirm_cancel = False
    world.start(arrival_check=False, reply_wait_s=0.3)
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    world.events.wait_stage("r1", S.NAVIGATING)
    stop = world.submit("stop", "s1")
    assert stop.reply is not None and "may still be moving" in stop.reply
    assert "Stopped" not in stop.reply


def test_several_alike_ask_and_the_answer_goes_on(world: World) -> None:
    two_mailboxes(world)
    world.start(arrival_check=False)
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    asking = world.events.wait_stage("r1", S.ASKING)[-1]
    assert asking.question is not None
    assert asking.question.text.startswith("I see two mailboxes: the mailbox on the left, 2.0 m")
    assert [o.index for o in asking.question.options] == [0, 1]
    assert world.navigator.commands == []
    answer = world.submit("the right one", "a1")
    assert answer.intent is Intent.ANSWER and answer.request_id == "r1"
    assert grounding(world).detection == LARGE_BOX  # the right one of the two
    assert world.navigator.wait_command().request_id == "r1"


def test_a_button_answers_by_option(world: World) -> None:
    two_mailboxes(world)
    world.start(arrival_check=False)
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    world.events.wait_stage("r1", S.ASKING)
    bad = world.submit("the third", "a1", answer_to="r1", option=5)
    assert not bad.accepted and bad.error is not None
    assert bad.error.code is ErrorCode.INVALID_REQUEST
    assert world.submit("the left one", "a2", answer_to="r1", option=0).accepted
    assert grounding(world).detection == SMALL_BOX


def test_a_new_destination_supersedes_the_question(world: World) -> None:
    two_mailboxes(world)
    world.start(arrival_check=False)
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    world.events.wait_stage("r1", S.ASKING)
    world.vlm.result = world.vlm.result.model_copy(update={"selected": 1})
    assert world.submit("take me to the big mailbox", "r2").intent is Intent.NAVIGATE
    assert world.events.wait_terminal("r1")[-1].stage is S.CANCELED
    assert world.navigator.wait_command().request_id == "r2"


def test_an_unanswered_question_ends_the_request(world: World) -> None:
    two_mailboxes(world)
    world.start(question_timeout_s=0.3)
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    last = world.events.wait_terminal("r1")[-1]
    assert last.stage is S.CANCELED and "No answer" in last.message


def test_no_declines_an_unmet_attribute(world: World) -> None:
    world.vlm.result = world.vlm.result.model_copy(
        update={
            "detections": [LARGE_BOX],
            "selected": None,
            "unmet": "the mailbox I can see is blue, not red",
        }
    )
    world.start()
    world.ready()
    assert world.submit("go to the red mailbox", "r1").accepted
    asking = world.events.wait_stage("r1", S.ASKING)[-1]
    assert asking.question is not None
    assert asking.question.text.startswith("The mailbox I can see is blue, not red.")
    assert world.submit("no", "a1").reply == "All right, I'm not going anywhere."
    assert world.events.wait_terminal("r1")[-1].stage is S.CANCELED


def test_go_back_drives_to_where_the_last_drive_started(world: World) -> None:
    world.start(arrival_check=False)
    world.ready()
    assert world.submit("go back", "b0").reply == "I have no earlier starting point to go back to."
    assert world.submit(TEXT, "r1").accepted
    world.navigator.wait_command()
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    world.events.wait_terminal("r1")
    back = world.submit("go back", "b1")
    assert back.intent is Intent.GO_BACK and back.request_id == "b1"
    command = world.navigator.wait_command(1)
    assert command.request_id == "b1"
    assert (round(command.goal.position.x, 1), round(command.goal.position.y, 1)) == (3.1, 1.0)
    assert len(world.vlm.calls) == 1


def test_the_arrival_check_looks_again(world: World) -> None:
    world.start(arrival_tolerance_m=2.5)
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    world.navigator.wait_command()
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    world.ready()  # the frame taken on arrival
    last = world.events.wait_terminal("r1")[-1]
    assert last.stage is S.SUCCEEDED
    assert last.arrival is not None and last.arrival.verified
    assert last.message == "I'm at the mailbox."
    assert len(world.vlm.calls) == 2 and world.vlm.calls[1][1].text == "the mailbox"


def test_a_failed_arrival_check_says_so(world: World) -> None:
    world.start(arrival_tolerance_m=0.5)  # the fake frames put the mailbox 2 m away
    world.ready()
    assert world.submit(TEXT, "r1").accepted
    world.navigator.wait_command()
    world.navigator.finish("r1", NavOutcome.SUCCEEDED)
    world.ready()
    last = world.events.wait_terminal("r1")[-1]
    assert last.arrival is not None and not last.arrival.verified
    assert "it is not in front of me" in last.message


def test_what_do_you_see_is_the_vlms_description_of_the_frame(world: World) -> None:
    seen: list[DescribeQuery] = []

    def describe(query: Query) -> None:
        assert query.attachment is not None
        seen.append(decode(DescribeQuery, query.attachment))
        reply_model(
            query, SceneDescription(reply="I see a mailbox.", model="fake-vl", server_time_s=0.1)
        )

    world.start()
    world.ready()
    assert world.submit("what do you see?", "d0").reply is not None  # no describe: says why
    handle = world.bus.serve(keys.vlm_describe(), describe)
    try:
        answer = world.submit("What do you see?", "d1")
    finally:
        handle.close()
    assert answer.intent is Intent.DESCRIBE and answer.reply == "I see a mailbox."
    assert len(seen) == 1 and world.vlm.calls == []
