"""The shared ways of putting failures into words, and the service handles closed last first."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from shared.errors import QUOTE_CHARS, all_errors, error_of, first_error
from shared.messages import ErrorCode, ErrorInfo, GoalQuery, ServiceError, encode
from shared.runtime import Handles


def test_first_error_names_the_field_or_the_whole():
    with pytest.raises(ValidationError) as field:
        ServiceError.model_validate({"error": {"code": "nonsense", "message": "m"}})
    assert first_error(field.value).startswith("error.code: Input should be ")
    with pytest.raises(ValidationError) as whole:
        GoalQuery.model_validate_json(b"[1]")
    assert first_error(whole.value, "attachment").startswith("attachment: ")


def test_all_errors_says_each_complaint_up_to_a_limit():
    with pytest.raises(ValidationError) as three:
        ErrorInfo.model_validate({"code": "nonsense", "message": 3, "extra": 1})
    said = all_errors(three.value)
    assert said.count("; ") == 2 and said.startswith("code: Input should be ")
    assert all_errors(three.value, limit=1).endswith("; and 2 more")


def test_error_of_reads_a_service_error_else_quotes_the_start_of_what_came():
    info = ErrorInfo(code=ErrorCode.BUSY, message="busy now")
    assert error_of(encode(ServiceError(error=info)), "vlm") == info
    garbled = error_of(b"\xff" + b"x" * 500, "the coordinator")
    assert garbled.code is ErrorCode.INTERNAL
    assert garbled.message == "the coordinator failed: \ufffd" + "x" * (QUOTE_CHARS - 1)


def test_handles_close_last_first_and_once():
    closed: list[str] = []

    class Handle:
        def __init__(self, name: str) -> None:
            self.name = name

        def close(self) -> None:
            closed.append(self.name)

    handles = Handles()
    handles.add(Handle("subscription"))
    handles.add(Handle("queryable"), Handle("token"))
    handles.close()
    handles.close()
    assert closed == ["token", "queryable", "subscription"]
