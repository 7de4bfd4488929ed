"""Key expressions received from the bus: a request id out of any key, or a ValueError.

The gateway reads request ids out of event keys, the coordinator out of navigation keys; a
key chunk is what ends up in logs and records, so it must be exactly the characters allowed.
"""

from __future__ import annotations

import re
import string

from hypothesis import example, given, settings
from hypothesis import strategies as st

from shared import keys

FUZZ = settings.get_profile("langnav-fuzz")

_CHUNK_CHARS = string.ascii_letters + string.digits + "_.-"
_chunks = st.text(_CHUNK_CHARS, min_size=1, max_size=12)
_PLAIN = re.compile(r"[A-Za-z0-9_.-]+")


@FUZZ
@given(value=st.text(max_size=12) | _chunks.map(lambda c: c + "\n") | _chunks)
@example(value="bot1\n").via("$ matches before a final newline")
def test_a_chunk_is_plain_characters_or_a_value_error(value: str) -> None:
    try:
        checked = keys.chunk(value)
    except ValueError as exc:
        assert repr(value) in str(exc)
        return
    assert checked == value
    assert value == keys.ANY or _PLAIN.fullmatch(value)


@FUZZ
@given(robot=_chunks, request_id=_chunks)
def test_request_ids_read_back_from_the_keys_they_built(robot: str, request_id: str) -> None:
    assert keys.event_request_id(keys.request_events(robot, request_id)) == request_id
    assert keys.nav_request_id(keys.nav_progress(robot, request_id)) == request_id
    assert keys.nav_request_id(keys.nav_result(robot, request_id)) == request_id
    assert keys.robot_of(keys.request_events(robot, request_id)) == robot


_parts = st.sampled_from(["langnav", "v1", "robots", "requests", "events", "navigate", "", "*"])


@FUZZ
@given(
    key=st.lists(_parts | _chunks | st.text(max_size=6), max_size=9).map("/".join)
    | st.builds(
        lambda robot, request_id, tail: keys.request(robot, "x")[: -len("x")] + request_id + tail,
        _chunks,
        st.text(max_size=8),
        st.sampled_from(["/events", "/events/", "/progress", ""]),
    )
)
@example(key="langnav/v1/robots/bot1/requests/r1\n/events").via("a newline in an id")
def test_any_key_gives_a_plain_request_id_or_a_value_error(key: str) -> None:
    for read in (keys.event_request_id, keys.nav_request_id):
        try:
            request_id = read(key)
        except ValueError as exc:
            assert str(exc)
            continue
        assert request_id == keys.ANY or _PLAIN.fullmatch(request_id), request_id
