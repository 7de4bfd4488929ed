"""The gateway's pure core: event ordering, frame parsing, error mapping."""

from __future__ import annotations

import pytest

from gateway.core.errors import ApiError, code_for_status, status_for
from gateway.core.frames import CancelFrame, EventSequencer, SubmitFrame, parse_client_frame
from shared.messages import ErrorCode, RequestEvent, RequestStage


def event(seq: int, stage: RequestStage = RequestStage.LOCATING, rid: str = "r1") -> RequestEvent:
    return RequestEvent(request_id=rid, robot="bot1", seq=seq, stage=stage, message=f"e{seq}")


def test_sequencer_releases_in_order_and_drops_duplicates():
    seq = EventSequencer("r1")
    assert seq.push(event(2)) == []
    assert seq.push(event(2)) == []
    assert [e.seq for e in seq.push(event(0))] == [0]
    assert [e.seq for e in seq.push(event(1))] == [1, 2]
    assert seq.push(event(1)) == []
    assert [e.seq for e in seq.push(event(3))] == [3]


def test_sequencer_stops_at_the_terminal_event():
    seq = EventSequencer("r1")
    seq.push(event(3))
    seq.push(event(2, RequestStage.SUCCEEDED))
    seq.push(event(0, RequestStage.ACCEPTED))
    released = seq.push(event(1))
    assert [e.seq for e in released] == [1, 2]
    assert seq.finished
    assert seq.push(event(3)) == []


def test_sequencer_ignores_other_requests():
    seq = EventSequencer("r1")
    assert seq.push(event(0, rid="r2")) == []
    assert [e.seq for e in seq.push(event(0))] == [0]


def test_client_frames():
    assert parse_client_frame('{"text": " go "}', 10) == SubmitFrame(text="go")
    assert parse_client_frame('{"type": "submit", "text": "go", "ref": "a"}', 10) == SubmitFrame(
        text="go", ref="a"
    )
    assert parse_client_frame('{"type": "cancel", "request_id": "abc"}', 10) == CancelFrame(
        request_id="abc"
    )
    with pytest.raises(ApiError) as too_long:
        parse_client_frame('{"text": "12345678901"}', 10)
    assert too_long.value.info.code is ErrorCode.INVALID_REQUEST


def test_error_mapping():
    assert status_for(ErrorCode.BUSY) == 409
    assert status_for(ErrorCode.INVALID_REQUEST) == 422
    assert status_for(ErrorCode.TIMEOUT) == 504
    assert status_for(ErrorCode.NAVIGATION_FAILED) == 502
    assert code_for_status(413) is ErrorCode.PAYLOAD_TOO_LARGE
    assert code_for_status(418) is ErrorCode.INVALID_REQUEST
    assert code_for_status(500) is ErrorCode.INTERNAL


def test_an_empty_api_key_is_refused_not_taken_as_set():
    import pydantic

    from gateway.config import GatewaySettings

    with pytest.raises(pydantic.ValidationError):
        GatewaySettings(api_key="")
