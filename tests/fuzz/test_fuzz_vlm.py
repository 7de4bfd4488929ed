"""VLM answers and box conventions against anything a VLM server may send back.

Any answer text is a parsed answer or a ``VlmError`` (``vlm_bad_answer``); any response body is a
``LocateResult`` whose boxes lie inside the image, or a ``VlmError``. Answers written in each
shape the parser accepts read back as what was written, and a box survives the trip to every
convention and back.
"""

from __future__ import annotations

import email.parser
import encodings
import http.client
import json
import math
import pkgutil
from typing import Any

import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from shared.boxes import BoxConvention, BoxFrame
from shared.messages import ErrorCode
from vlm.adapters.http_pool import HttpResponse
from vlm.answers import MAX_ANSWER_CHARS, AnswerObject, VlmAnswer, parse_answer
from vlm.backends import Backend
from vlm.core import CallConfig, ImageFormat, PreparedCall, finish_call, map_box
from vlm.errors import VlmError
from vlm.prompts import ModelFamily

FUZZ = settings.get_profile("langnav-fuzz")


def parsed(content: str) -> VlmAnswer | None:
    """Return the parsed answer, or None when the parser refused it as a bad answer."""
    try:
        return parse_answer(content)
    except VlmError as exc:
        assert exc.code is ErrorCode.VLM_BAD_ANSWER and exc.message
        return None


# Pieces of answers, so that random text often looks like one.
_PIECES = [
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    '"',
    "'",
    "\\",
    "\n",
    " ",
    "```json\n",
    "```",
    "<think>",
    "</think>",
    "<ref>",
    "</ref>",
    "<box>",
    "</box>",
    "Target: ",
    "Reply: ",
    '"target"',
    '"found"',
    '"objects"',
    '"bbox_2d"',
    "'box_2d'",
    '"label"',
    "true",
    "None",
    "null",
    "NaN",
    "Infinity",
    "-1e999",
    "1" + "0" * 400,
    "[1, 2, 3, 4]",
    "[[10, 20, 30, 40]]",
    "chair",
]
_answer_like = st.lists(st.sampled_from(_PIECES) | st.text(max_size=4), max_size=40).map("".join)


@FUZZ
@given(content=st.one_of(st.text(), _answer_like))
@example(content="[" * 5000).via("nesting deeper than the JSON decoder recurses")
@example(content='{"objects": ' + "[" * 3000 + "]" * 3000 + "}").via("deep JSON in an answer")
@example(content="<ref>chair</ref><box>[1" + "0" * 400 + ", 0, 5, 5]</box>").via("huge int")
@example(content="x" * (MAX_ANSWER_CHARS + 1))
# Runs a model stuck on one token writes: each scan cost the square of its length (30-60 s
# for 64 kB of newlines or spaces); now one pass.
@example(content="\n" * MAX_ANSWER_CHARS)
@example(content=" \n" * (MAX_ANSWER_CHARS // 2))
@example(content="Target: a\nReply: a" + " " * (MAX_ANSWER_CHARS - 30) + "b")
@example(content="<box>" * (MAX_ANSWER_CHARS // 5))
@example(content="<ref>" * (MAX_ANSWER_CHARS // 5 - 1) + "<box>")
# A string left open, with escaped quotes in it: each was a new string's start.
@example(content='["' + '\\"' * (MAX_ANSWER_CHARS // 2 - 2) + "]")
# A loose literal tried from each of 64 openings of 64 kB: seconds, before a budget bounded it.
@example(content="[" * 64 + "1," * (MAX_ANSWER_CHARS // 2 - 40) + "]x")
@example(content="Target: 'chair'  \nReply: \"Here.\"  \n<ref>chair</ref><box>[1, 2, 3, 4]</box>")
def test_any_answer_text_is_an_answer_or_a_bad_answer(content: str) -> None:
    answer = parsed(content)
    if answer is None:
        return
    assert answer.found in (True, False)
    for obj in answer.objects:
        assert obj.label and obj.label == obj.label.strip()
        assert len(obj.box) == 4 and all(isinstance(v, float) for v in obj.box)


# ---------------------------------------------------------------- answers written, read back

_label = st.text(st.sampled_from("abcdefghij "), min_size=1, max_size=12).filter(
    lambda s: s.strip() == s and s.strip() not in ("", "none", "null")
)
# No "<" (a tag), "`" (a fence) or line break (InternVL's reply is one line).
_reply = st.text(
    st.characters(exclude_characters="<`\n\r", exclude_categories=["Cs", "Cc"]), max_size=30
).map(str.strip)
_numbers = st.integers(-2000, 4000) | st.floats(-2000, 4000, allow_nan=False)
_box = st.tuples(_numbers, _numbers, _numbers, _numbers)
Written = tuple[str, list[tuple[str, tuple[Any, ...]]], str, bool]
"""An answer as written: target, objects (label, box numbers, int or float), reply, found."""


@st.composite
def answers(draw: st.DrawFn) -> Written:
    """Return a target, its objects (label, box), a reply and ``found``."""
    target = draw(_label)
    objects = draw(st.lists(st.tuples(_label | st.just(target), _box), max_size=3))
    return target, objects, draw(_reply), draw(st.booleans())


def _written(answer: Written, how: str, key: str) -> str:
    target, objects, reply, found = answer
    value = {
        "target": target,
        "found": found,
        "reply": reply,
        "objects": [{key: list(box), "label": label} for label, box in objects],
    }
    if how == "json":
        return json.dumps(value)
    if how == "fenced":
        return f"Here you are:\n```json\n{json.dumps(value, indent=2)}\n```\nDone."
    if how == "unclosed":
        return f"```json\n{json.dumps(value)}\n"
    if how == "python":
        return str(value)
    if how == "think":
        return f"<think>Which {{one}} [is it]?</think>\n{json.dumps(value)}"
    assert how == "internvl"
    boxes = "".join(
        f"<ref>{label}</ref><box>[{', '.join(str(v) for v in box)}]</box>" for label, box in objects
    )
    return f"Target: {target}\nReply: {reply}\n{boxes}"


@FUZZ
@given(
    answer=answers(),
    how=st.sampled_from(["json", "fenced", "unclosed", "python", "think", "internvl"]),
    key=st.sampled_from(["bbox_2d", "box_2d", "bbox", "box"]),
)
@example(answer=("a", [("a", (0, 0, 5, 5))], "", True), how="internvl", key="box").via(
    'an empty "Reply:" took the next line as the reply'
)
def test_an_answer_reads_back_as_written(answer: Written, how: str, key: str) -> None:
    target, objects, reply, found = answer
    # InternVL's reply line loses quotes around it.
    assume(how != "internvl" or reply == reply.strip("\"'"))
    got = parse_answer(_written(answer, how, key))
    assert got.target == target
    assert got.reply == reply
    assert got.objects == tuple(
        AnswerObject(label=label, box=tuple(float(v) for v in box))  # type: ignore[arg-type]
        for label, box in objects
    )
    # InternVL's notation has no "found": a box found it.
    assert got.found == (bool(objects) if how == "internvl" else found)


# ---------------------------------------------------------------- boxes

_conventions = st.sampled_from(list(BoxConvention))
_any_float = st.floats() | st.integers(-(10**30), 10**30).map(float)


@FUZZ
@given(convention=_conventions, width=st.integers(-3, 5000), height=st.integers(-3, 5000))
@example(convention=BoxConvention.QWEN25, width=1, height=201)
def test_a_box_frame_is_built_or_refused_with_a_value_error(
    convention: BoxConvention, width: int, height: int
) -> None:
    try:
        frame = BoxFrame(convention, width, height)
    except ValueError as exc:
        assert str(exc)
        return
    assert all(v > 0 and math.isfinite(v) for v in frame.extent)


@FUZZ
@given(
    convention=_conventions,
    size=st.tuples(st.integers(1, 4000), st.integers(1, 4000)).filter(
        lambda s: max(s) / min(s) <= 200
    ),
    corners=st.tuples(*[st.floats(0, 1)] * 4),
)
def test_a_box_survives_every_convention_and_back(
    convention: BoxConvention, size: tuple[int, int], corners: tuple[float, float, float, float]
) -> None:
    width, height = size
    frame = BoxFrame(convention, width, height)
    a, b, c, d = corners
    box = (a * width, b * height, c * width, d * height)
    back = frame.to_source(frame.from_source(box))
    assert back == pytest.approx(box, rel=1e-9, abs=1e-9)


@FUZZ
@given(
    convention=_conventions,
    values=st.lists(_any_float, min_size=0, max_size=6),
    size=st.tuples(st.integers(1, 3000), st.integers(1, 3000)).filter(
        lambda s: max(s) / min(s) <= 200
    ),
)
def test_any_numbers_map_to_a_box_inside_the_image_or_a_value_error(
    convention: BoxConvention, values: list[float], size: tuple[int, int]
) -> None:
    frame = BoxFrame(convention, *size)
    try:
        bbox = map_box(values, frame)
    except ValueError as exc:
        assert str(exc)
        return
    assert len(values) == 4
    assert 0.0 <= bbox.x_min < bbox.x_max <= size[0]
    assert 0.0 <= bbox.y_min < bbox.y_max <= size[1]


# ---------------------------------------------------------------- whole responses


def _config(backend: Backend, convention: BoxConvention) -> CallConfig:
    return CallConfig(
        backend=backend,
        model="m",
        family=ModelFamily.GENERIC,
        convention=convention,
        min_pixels=4 * 28 * 28,
        max_pixels=16384 * 28 * 28,
        image_format=ImageFormat.JPEG,
        jpeg_quality=90,
        max_tokens=512,
        structured_output=True,
        extra_body={},
    )


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=10,
)
_content = st.one_of(
    _answer_like,
    answers().map(lambda a: _written(a, "json", "bbox_2d")),
    _json,
    st.lists(st.fixed_dictionaries({"type": st.just("text"), "text": _answer_like}), max_size=2),
)


@st.composite
def responses(draw: st.DrawFn, backend: Backend) -> Any:
    """A decoded JSON response body: well formed, partly formed, or anything."""
    content = draw(_content)
    if backend is Backend.OLLAMA:
        formed: Any = {"model": draw(_json), "message": {"role": "assistant", "content": content}}
        formed["done_reason"] = draw(st.sampled_from(["stop", "length", None]))
    else:
        choice = {"message": {"content": content}, "finish_reason": draw(_json)}
        formed = {"model": draw(_json), "choices": [choice]}
    return draw(
        st.one_of(
            st.just(formed),
            st.just({"error": draw(_json)}),
            _json,
            st.builds(
                lambda extra: {**formed, **extra}, st.dictionaries(st.text(max_size=8), _json)
            ),
        )
    )


def _nested(depth: int, inner: Any = None) -> Any:
    value = inner
    for _ in range(depth):
        value = [value]
    return value


# Nesting json.loads took, a few frames up the stack, but quoting it for the error did not.
_DEEP = _nested(1500)
_DEEP_RESPONSES = [
    _DEEP,
    {"error": {"message": _DEEP}},
    {"choices": [{"message": {"content": [{"text": _DEEP}]}}]},
]


@pytest.mark.parametrize("backend", list(Backend))
@pytest.mark.parametrize("response", _DEEP_RESPONSES, ids=["bare", "error", "parts"])
def test_a_response_nested_too_deeply_is_a_bad_answer(backend: Backend, response: Any) -> None:
    call = PreparedCall(body=b"", frame=BoxFrame(BoxConvention.QWEN3, 64, 48))
    with pytest.raises(VlmError, match="nested too deeply") as info:
        finish_call(_config(backend, BoxConvention.QWEN3), call, response, 0.25)
    assert info.value.code is ErrorCode.VLM_BAD_ANSWER


@FUZZ
@given(
    data=st.data(),
    backend=st.sampled_from(list(Backend)),
    convention=_conventions,
    size=st.tuples(st.integers(1, 2000), st.integers(1, 2000)).filter(
        lambda s: max(s) / min(s) <= 200
    ),
)
def test_any_response_is_a_locate_result_inside_the_image_or_a_vlm_error(
    data: st.DataObject, backend: Backend, convention: BoxConvention, size: tuple[int, int]
) -> None:
    config = _config(backend, convention)
    call = PreparedCall(body=b"", frame=BoxFrame(convention, *size))
    response = data.draw(responses(backend), label="response")
    try:
        result = finish_call(config, call, response, 0.25)
    except VlmError as exc:
        assert exc.code is ErrorCode.VLM_BAD_ANSWER and exc.message
        return
    assert result.found == bool(result.detections)
    assert result.reply
    for detection in result.detections:
        box = detection.bbox
        assert 0.0 <= box.x_min < box.x_max <= size[0]
        assert 0.0 <= box.y_min < box.y_max <= size[1]


# ---------------------------------------------------------------- the HTTP body

_CHARSETS = sorted(m.name for m in pkgutil.iter_modules(encodings.__path__)) + ["x-bogus", ""]


@FUZZ
@given(
    charset=st.sampled_from(_CHARSETS),
    body=st.one_of(
        st.binary(max_size=64),
        st.builds(lambda n: b"[" * n, st.integers(0, 200_000)),
        answers()
        .map(lambda a: json.dumps({"choices": [{"message": {"content": str(a)}}]}))
        .map(str.encode),
    ),
)
@example(charset="idna", body=b"\x80").via("a codec without errors='replace'")
@example(charset="utf-8", body=b"[" * 100_000).via("nested deeper than json.loads recurses")
def test_a_response_body_is_text_and_json_or_a_value_error(charset: str, body: bytes) -> None:
    headers = email.parser.Parser(_class=http.client.HTTPMessage).parsestr(
        f"Content-Type: application/json; charset={charset}\r\n\r\n"
    )
    response = HttpResponse(status=200, reason="OK", headers=headers, body=body)
    assert isinstance(response.text, str)
    try:
        response.json()
    except ValueError as exc:
        assert str(exc)
