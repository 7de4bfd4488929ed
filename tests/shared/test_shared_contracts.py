"""Message models and key builders: the contracts between services."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from shared import keys
from shared.messages import (
    BBox,
    ChooseQuery,
    Detection,
    LocateResult,
    RequestStage,
    SubmitRequest,
    decode,
    encode,
    encoding_of,
)


def test_key_space_is_hierarchical_and_versioned() -> None:
    assert keys.requests("bot1") == "langnav/v1/robots/bot1/requests"
    assert keys.request_events("bot1", "abc") == "langnav/v1/robots/bot1/requests/abc/events"
    assert keys.request_events("bot1") == "langnav/v1/robots/bot1/requests/*/events"
    assert keys.robot_status() == "langnav/v1/robots/*/status"
    assert keys.request_history("bot1") == "langnav/v1/robots/bot1/history"
    assert keys.nav_result("bot1", "r1") == "langnav/v1/robots/bot1/navigate/r1/result"
    assert keys.alive("coordinator", "c1") == "langnav/v1/alive/coordinator/c1"
    assert keys.vlm_describe() == "langnav/v1/vlm/describe"
    assert keys.vlm_choose() == "langnav/v1/vlm/choose"
    assert keys.robot_of(keys.robot_status("bot7")) == "bot7"
    assert keys.nav_request_id(keys.nav_progress("bot1", "r-2")) == "r-2"
    assert keys.nav_request_id(keys.nav_result("bot1", "r1")) == "r1"
    for other in (keys.request_events("bot1", "r1"), keys.navigate("bot1"), "a/b/c/d/e/f/g"):
        with pytest.raises(ValueError, match="not a navigation key"):
            keys.nav_request_id(other)
    assert keys.event_request_id(keys.request_events("bot1", "r-3")) == "r-3"
    for other in (keys.request("bot1", "r1"), keys.nav_progress("bot1", "r1"), "a/b/c/d/e/f/g"):
        with pytest.raises(ValueError, match="not a request event key"):
            keys.event_request_id(other)


@pytest.mark.parametrize("bad", ["", "a/b", "**", "a*", "$x", "bot 1"])
def test_ids_must_be_single_plain_chunks(bad: str) -> None:
    with pytest.raises(ValueError):
        keys.requests(bad)


def test_bridge_keys_follow_zenoh_bridge_ros2dds() -> None:
    assert keys.ros_key("bot1", "/camera/color/image_raw") == "bot1/camera/color/image_raw"
    assert keys.ros_key("", "/tf") == "tf"
    a = keys.action_keys("bot1", "/navigate_to_pose")
    assert a.send_goal == "bot1/navigate_to_pose/_action/send_goal"
    assert a.feedback == "bot1/navigate_to_pose/_action/feedback"
    assert a.status == "bot1/navigate_to_pose/_action/status"


def test_submit_request_strips_and_rejects_empty_text() -> None:
    assert SubmitRequest(text="  Reach the person ").text == "Reach the person"
    for bad in ["", "   ", "x" * 1001]:
        with pytest.raises(ValidationError):
            SubmitRequest(text=bad)
    with pytest.raises(ValidationError):
        SubmitRequest(text="ok", request_id="a/b")


def test_messages_round_trip_and_reject_unknown_fields() -> None:
    msg = SubmitRequest(text="Reach the mailbox", request_id="r1")
    assert decode(SubmitRequest, encode(msg)) == msg
    assert encoding_of(SubmitRequest) == "application/json;SubmitRequest"
    with pytest.raises(ValidationError):
        decode(SubmitRequest, b'{"text": "x", "txet": "y"}')
    with pytest.raises(ValidationError):
        decode(SubmitRequest, b"{not json")


def test_bbox_must_be_ordered_and_finite() -> None:
    assert BBox(x_min=1, y_min=2, x_max=5, y_max=10).center == (3.0, 6.0)
    for args in [(5, 2, 1, 10), (1, 2, 1, 10), (0, 0, float("nan"), 1), (0, 0, float("inf"), 1)]:
        with pytest.raises(ValidationError):
            BBox(x_min=args[0], y_min=args[1], x_max=args[2], y_max=args[3])


def test_terminal_stages() -> None:
    assert {s for s in RequestStage if s.terminal} == {
        RequestStage.SUCCEEDED,
        RequestStage.FAILED,
        RequestStage.CANCELED,
    }


def test_a_locate_result_selects_one_of_its_detections_or_none() -> None:
    chair = Detection(label="chair", bbox=BBox(x_min=1, y_min=1, x_max=9, y_max=9))
    both = [chair, chair.model_copy(update={"description": "red chair"})]
    result = LocateResult(found=True, detections=both, reply="r", model="m", server_time_s=0.1)
    assert result.selected is None and result.unmet is None
    assert LocateResult.model_validate({**result.model_dump(), "selected": 1}).selected == 1
    for bad in (2, -1):
        with pytest.raises(ValidationError):
            LocateResult.model_validate({**result.model_dump(), "selected": bad})


def test_a_choose_query_needs_options() -> None:
    assert ChooseQuery(request_id="r1", text="the sofa", options=["sofa"]).options == ["sofa"]
    with pytest.raises(ValidationError):
        ChooseQuery(request_id="r1", text="the sofa", options=[])
