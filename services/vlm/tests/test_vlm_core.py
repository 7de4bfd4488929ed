"""Unit tests of the VLM proxy core: request preparation, box mapping, result, settings."""

from __future__ import annotations

import base64
import io
import json
import logging
from typing import Any

import numpy as np
import pytest
from PIL import Image
from pydantic import ValidationError

from shared.boxes import BoxConvention, BoxFrame
from shared.messages import ErrorCode, LocateResult
from vlm.answers import AnswerObject, VlmAnswer, parse_answer
from vlm.backends import Backend
from vlm.config import VlmSettings
from vlm.core import (
    CallConfig,
    ImageFormat,
    encode_image,
    finish_call,
    finish_choose,
    finish_describe,
    locate_result,
    map_box,
    prepare_call,
    prepare_choose,
    prepare_describe,
)
from vlm.errors import VlmError
from vlm.prompts import ModelFamily, answer_schema, system_prompt

FRAME = np.random.default_rng(3).integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
QWEN25 = BoxFrame(BoxConvention.QWEN25, 640, 480)


def config(**overrides: Any) -> CallConfig:
    return VlmSettings(**overrides).call_config()


def body_of(call_config: CallConfig, text: str = "I need to send a letter") -> dict[str, Any]:
    body: dict[str, Any] = json.loads(prepare_call(call_config, FRAME, text).body)
    return body


# ---------------------------------------------------------------- encoding


def test_jpeg_and_png_encoding_round_trip() -> None:
    rng = np.random.default_rng(1)
    pixels = rng.integers(0, 256, size=(48, 64, 3), dtype=np.uint8)
    png = encode_image(pixels, ImageFormat.PNG, 90)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), pixels)
    jpeg = encode_image(pixels, ImageFormat.JPEG, 90)
    decoded = Image.open(io.BytesIO(jpeg))
    assert decoded.format == "JPEG" and decoded.size == (64, 48)


def test_encode_refuses_non_rgb_arrays() -> None:
    with pytest.raises(ValueError, match="RGB"):
        encode_image(np.zeros((4, 4), dtype=np.uint8), ImageFormat.JPEG, 90)


# ---------------------------------------------------------------- request preparation


def test_default_call_is_the_agreed_openai_request() -> None:
    call = prepare_call(config(), FRAME, "I need to send a letter")
    assert call.frame == QWEN25
    body = json.loads(call.body)
    assert body["model"] == "qwen2.5-vl-7b-instruct"
    assert body["temperature"] == 0.0 and body["max_tokens"] == 512
    system, user = body["messages"]
    assert system == {
        "role": "system",
        "content": system_prompt(ModelFamily.QWEN25, BoxConvention.QWEN25, width=640, height=480),
    }
    image_part, text_part = user["content"]
    assert text_part == {"type": "text", "text": "Request: I need to send a letter"}
    url = image_part["image_url"]["url"]
    assert url.startswith("data:image/jpeg;base64,")
    sent = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1])))
    assert sent.format == "JPEG" and sent.size == (640, 480)
    assert body["response_format"] == {
        "type": "json_schema",
        "json_schema": {
            "name": "locate_answer",
            "strict": True,
            "schema": answer_schema(BoxConvention.QWEN25),
        },
    }


def test_ollama_call_uses_the_native_chat_shape() -> None:
    body = body_of(config(backend="ollama", model="qwen2.5vl:7b", max_tokens=300))
    system, user = body["messages"]
    assert system["role"] == "system" and '"bbox_2d"' in system["content"]
    assert user["role"] == "user" and user["content"] == "Request: I need to send a letter"
    (image,) = user["images"]
    assert Image.open(io.BytesIO(base64.b64decode(image))).size == (640, 480)
    assert body["stream"] is False
    assert body["options"] == {"temperature": 0.0, "num_predict": 300}
    assert body["format"] == answer_schema(BoxConvention.QWEN25)


def test_gemini_schema_uses_box_2d_and_internvl_gets_none() -> None:
    gemini = body_of(config(model="gemini-2.5-flash"))
    items = gemini["response_format"]["json_schema"]["schema"]["properties"]["objects"]["items"]
    assert items["required"] == ["box_2d", "label", "description"]
    assert "[ymin, xmin, ymax, xmax]" in gemini["messages"][0]["content"]
    internvl = body_of(config(model="OpenGVLab/InternVL3-8B"))
    assert "response_format" not in internvl
    assert "<ref>" in internvl["messages"][0]["content"]


def test_structured_output_off_and_extra_body() -> None:
    body = body_of(
        config(structured_output=False, extra_body={"top_k": 1, "max_tokens": 64}),
    )
    assert "response_format" not in body
    assert body["top_k"] == 1 and body["max_tokens"] == 64
    ollama = body_of(config(backend="ollama", extra_body={"options": {"num_ctx": 8192}}))
    assert ollama["options"] == {"temperature": 0.0, "num_predict": 512, "num_ctx": 8192}


def test_png_sends_the_exact_pixels() -> None:
    body = body_of(config(image_format="png"))
    url = body["messages"][1]["content"][0]["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    decoded = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
    assert np.array_equal(np.asarray(decoded), FRAME)


def test_pixels_prompt_states_the_image_size() -> None:
    body = body_of(config(model="my-detector", convention="pixels"))
    assert "in pixels of the 640x480 image" in body["messages"][0]["content"]


def test_extreme_aspect_frames_are_invalid_only_for_qwen25() -> None:
    strip = np.zeros((2, 640, 3), dtype=np.uint8)
    with pytest.raises(VlmError, match="aspect ratio") as info:
        prepare_call(config(), strip, "Reach the person")
    assert info.value.code is ErrorCode.INVALID_REQUEST
    assert prepare_call(config(convention="qwen3"), strip, "Reach the person").frame.width == 640


# ---------------------------------------------------------------- boxes


@pytest.mark.parametrize(
    ("convention", "written"),
    [
        (BoxConvention.QWEN25, [322, 238, 644, 476]),
        (BoxConvention.QWEN3, [500, 500, 1000, 1000]),
        (BoxConvention.GEMINI, [500, 500, 1000, 1000]),
        (BoxConvention.NORMALIZED, [0.5, 0.5, 1.0, 1.0]),
        (BoxConvention.PIXELS, [320, 240, 640, 480]),
    ],
)
def test_map_box_reads_every_convention(convention: BoxConvention, written: list[float]) -> None:
    box = map_box(written, BoxFrame(convention, 640, 480))
    assert (box.x_min, box.y_min, box.x_max, box.y_max) == pytest.approx((320, 240, 640, 480))


def test_map_box_reads_gemini_y_first() -> None:
    # ymin 250, xmin 100, ymax 750, xmax 500 of 1000
    box = map_box([250, 100, 750, 500], BoxFrame(BoxConvention.GEMINI, 640, 480))
    assert (box.x_min, box.y_min, box.x_max, box.y_max) == pytest.approx((64, 120, 320, 360))


def test_map_box_clamps_to_the_image() -> None:
    box = map_box([-10, -5, 700, 500], QWEN25)
    assert (box.x_min, box.y_min, box.x_max, box.y_max) == (0.0, 0.0, 640.0, 480.0)
    relative = map_box([-3, 0, 1004, 1000], BoxFrame(BoxConvention.QWEN3, 640, 480))
    assert (relative.x_min, relative.x_max) == (0.0, 640.0)


@pytest.mark.parametrize(
    ("convention", "bbox", "reason"),
    [
        (BoxConvention.QWEN25, [200, 100, 100, 200], "inverted"),
        (BoxConvention.QWEN25, [100, 100, 100, 200], "inverted or empty"),
        (BoxConvention.QWEN25, [100, 200, 150, 150], "inverted"),
        (BoxConvention.QWEN25, [650, 10, 700, 50], "outside the image"),
        (BoxConvention.QWEN25, [-50, 10, -1, 50], "outside"),
        (BoxConvention.QWEN25, [100, 100, 100.5, 200], "smaller than 1 pixel"),
        (BoxConvention.QWEN25, [float("nan"), 1, 2, 3], "non-finite"),
        (BoxConvention.QWEN25, [1, 1, float("inf"), 3], "non-finite"),
        (BoxConvention.GEMINI, [500, 100, 400, 300], "needs ymin < ymax"),
        # A 0-1000 answer read as normalized lands beyond the image: the message says which.
        (BoxConvention.NORMALIZED, [100, 200, 300, 400], "0-1 x 0-1 in the normalized"),
        (BoxConvention.QWEN3, [500, 500, 500.5, 600], "smaller than 1 pixel"),
    ],
)
def test_map_box_rejects_degenerate_boxes(
    convention: BoxConvention, bbox: list[float], reason: str
) -> None:
    with pytest.raises(ValueError, match=reason):
        map_box(bbox, BoxFrame(convention, 640, 480))


# ---------------------------------------------------------------- result


def _result(answer: VlmAnswer, frame: BoxFrame = QWEN25) -> LocateResult:
    return locate_result(answer, frame=frame, model="qwen", server_time_s=0.25)


def test_result_keeps_every_box_of_the_target_only() -> None:
    answer = parse_answer(
        json.dumps(
            {
                "target": "Mail_box",
                "found": True,
                "reply": "You can send the letter by placing it in the mailbox.",
                "objects": [
                    {"bbox_2d": [322, 238, 644, 476], "label": "mail box"},
                    {"bbox_2d": [0, 0, 161, 119], "label": "person"},
                    {"bbox_2d": [161, 119, 322, 238], "label": "mail-box"},
                ],
            }
        )
    )
    result = _result(answer)
    assert result.found is True
    assert result.target == "Mail_box"
    assert result.reply == "You can send the letter by placing it in the mailbox."
    assert [d.label for d in result.detections] == ["mail box", "mail-box"]
    first = result.detections[0].bbox
    assert (first.x_min, first.y_min) == pytest.approx((320.0, 240.0))
    assert result.model == "qwen" and result.server_time_s == 0.25


def test_result_drops_degenerate_boxes_with_a_logged_reason(
    caplog: pytest.LogCaptureFixture,
) -> None:
    answer = VlmAnswer(
        target="chair",
        found=True,
        reply="I found a chair.",
        objects=(
            AnswerObject("chair", (300.0, 300.0, 200.0, 400.0)),
            AnswerObject("chair", (100.0, 100.0, 200.0, 200.0)),
        ),
    )
    with caplog.at_level(logging.WARNING, logger="vlm.core"):
        result = _result(answer)
    assert len(result.detections) == 1 and result.found
    assert any("inverted" in r.message for r in caplog.records)


def test_result_without_usable_boxes_is_not_found() -> None:
    answer = VlmAnswer(
        target="chair",
        found=True,
        reply="I found the chair.",
        objects=(AnswerObject("chair", (700.0, 10.0, 800.0, 50.0)),),
    )
    result = _result(answer)
    assert result.found is False and result.detections == []
    assert result.reply == "I could not locate the chair precisely in the image."
    no_boxes = _result(VlmAnswer(target="chair", found=True, reply="Here.", objects=()))
    assert no_boxes.found is False


def test_result_of_a_target_not_visible() -> None:
    said = _result(
        VlmAnswer(target="bus stop", found=False, reply="The bus stop is not visible.", objects=())
    )
    assert said.found is False and said.reply == "The bus stop is not visible."
    silent = _result(VlmAnswer(target="bus stop", found=False, reply="", objects=()))
    assert silent.reply == "The bus stop is not visible from here."
    unknown = _result(VlmAnswer(target=None, found=False, reply="", objects=()))
    assert unknown.reply == "What you asked for is not visible from here."
    # A box listed with found false is not a detection.
    listed = _result(
        VlmAnswer(
            target="chair",
            found=False,
            reply="No chair.",
            objects=(AnswerObject("chair", (1.0, 1.0, 50.0, 50.0)),),
        )
    )
    assert listed.found is False and listed.detections == []


def test_result_supplies_a_reply_when_the_model_gave_none() -> None:
    result = _result(parse_answer('[{"bbox_2d": [10, 10, 50, 50], "label": "person"}]'))
    assert result.found and result.reply == "I have located the person."


def test_finish_call_names_a_cut_answer() -> None:
    call_config = config()
    call = prepare_call(call_config, FRAME, "Reach the person")
    cut = {
        "choices": [
            {"message": {"content": '{"target": "person", "found": tr'}, "finish_reason": "length"}
        ]
    }
    with pytest.raises(VlmError, match=r"cut at max_tokens=512") as info:
        finish_call(call_config, call, cut, 0.1)
    assert info.value.code is ErrorCode.VLM_BAD_ANSWER


def test_finish_call_reads_the_served_model_name() -> None:
    call_config = config()
    call = prepare_call(call_config, FRAME, "Reach the person")
    data = {
        "model": "Qwen/Qwen2.5-VL-7B-Instruct",
        "choices": [{"message": {"content": '[{"bbox_2d": [1, 1, 60, 60], "label": "person"}]'}}],
    }
    result = finish_call(call_config, call, data, 0.1)
    assert result.model == "Qwen/Qwen2.5-VL-7B-Instruct" and result.found


# ---------------------------------------------------------------- settings


def test_settings_defaults_and_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    defaults = VlmSettings()
    assert defaults.backend is Backend.OPENAI
    assert defaults.base_url == "http://127.0.0.1:8001/v1"
    assert defaults.chat_url == "http://127.0.0.1:8001/v1/chat/completions"
    assert defaults.model == "qwen2.5-vl-7b-instruct"
    assert defaults.effective_family is ModelFamily.QWEN25
    assert defaults.effective_convention is BoxConvention.QWEN25
    assert defaults.api_key is None
    assert (defaults.min_pixels, defaults.max_pixels) == (3136, 12845056)
    assert defaults.image_format is ImageFormat.JPEG and defaults.jpeg_quality == 90
    assert defaults.max_in_flight == 4 and defaults.timeout_s == 30.0
    assert defaults.max_retries == 2 and defaults.connect_timeout_s == 5.0
    monkeypatch.setenv("LANGNAV_VLM_API_KEY", "sk-env")
    monkeypatch.setenv("LANGNAV_VLM_IMAGE_FORMAT", "png")
    monkeypatch.setenv("LANGNAV_VLM_BASE_URL", "https://vlm.example/v1/")
    monkeypatch.setenv("LANGNAV_VLM_BACKEND", "vllm")
    monkeypatch.setenv("LANGNAV_VLM_CONVENTION", "gemini")
    monkeypatch.setenv("LANGNAV_VLM_EXTRA_BODY", '{"top_k": 1}')
    settings = VlmSettings()
    assert settings.api_key is not None and settings.api_key.get_secret_value() == "sk-env"
    assert "sk-env" not in repr(settings)
    assert settings.image_format is ImageFormat.PNG
    assert settings.base_url == "https://vlm.example/v1"
    assert settings.backend is Backend.VLLM
    assert settings.effective_family is ModelFamily.QWEN25  # still guessed from the model
    assert settings.effective_convention is BoxConvention.GEMINI  # but overridden
    assert settings.extra_body == {"top_k": 1}


@pytest.mark.parametrize(
    ("backend", "url"),
    [
        ("openai", "http://127.0.0.1:8001/v1/chat/completions"),
        ("vllm", "http://127.0.0.1:8000/v1/chat/completions"),
        ("llamacpp", "http://127.0.0.1:8080/v1/chat/completions"),
        ("lmstudio", "http://127.0.0.1:1234/v1/chat/completions"),
        ("ollama", "http://127.0.0.1:11434/api/chat"),
    ],
)
def test_each_backend_has_a_default_url(backend: str, url: str) -> None:
    assert VlmSettings(backend=backend).chat_url == url


def test_ollama_base_url_drops_the_openai_suffix() -> None:
    settings = VlmSettings(backend="ollama", base_url="http://gpu:11434/v1/")
    assert settings.chat_url == "http://gpu:11434/api/chat"


@pytest.mark.parametrize(
    "kwargs",
    [
        {"base_url": "127.0.0.1:8001/v1"},
        {"min_pixels": 20000, "max_pixels": 10000},
        {"max_in_flight": 0},
        {"timeout_s": 0},
        {"image_format": "gif"},
        {"instance": "a/b"},
        {"backend": "tgi"},
        {"convention": "yolo"},
        {"family": "llava"},
        {"max_retries": -1},
        {"retry_backoff_s": 10.0, "retry_backoff_max_s": 1.0},
        {"api_key": ""},  # an empty key is a mistake, not a key
    ],
)
def test_settings_reject_bad_values(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        VlmSettings(**kwargs)  # type: ignore[arg-type]


# ---------------------------------------------------------------- several alike, describe, choose

CHAIRS: dict[str, Any] = {
    "target": "chair",
    "found": True,
    "reply": "I have located two chairs.",
    "objects": [
        {"bbox_2d": [10, 100, 100, 300], "label": "chair", "description": "red wooden chair"},
        {"bbox_2d": [0, 0, 0, 0], "label": "chair", "description": "a broken box"},
        {"bbox_2d": [20, 20, 60, 60], "label": "mailbox", "description": "blue mailbox"},
        {"bbox_2d": [400, 100, 500, 300], "label": "chair", "description": "green chair"},
    ],
}


@pytest.mark.parametrize(
    ("selected", "expected"),
    [(0, 0), (3, 1), (1, None), (2, None), (None, None), (9, None), ("3", 1), (True, None)],
)
def test_the_selected_instance_follows_its_box_into_the_detections(
    selected: object, expected: int | None
) -> None:
    # Object 1 has an empty box and object 2 another label: both are dropped, so the model's
    # index 3 is detection 1, and a pick of a dropped or absent object picks none.
    result = _result(parse_answer(json.dumps({**CHAIRS, "selected": selected, "unmet": None})))
    assert [d.description for d in result.detections] == ["red wooden chair", "green chair"]
    assert result.selected == expected and result.unmet is None


def test_an_unmet_attribute_keeps_what_was_seen_and_selects_none() -> None:
    answer = {**CHAIRS, "selected": 0, "unmet": "the chairs I can see are red and green"}
    result = _result(parse_answer(json.dumps(answer)))
    assert result.found and len(result.detections) == 2
    assert result.selected is None and result.unmet == "the chairs I can see are red and green"
    one = {**answer, "objects": CHAIRS["objects"][:1], "unmet": "the chair is red, not blue"}
    result = _result(parse_answer(json.dumps(one)))
    assert result.selected is None and result.unmet == "the chair is red, not blue"


def test_one_instance_is_selected_even_when_the_model_says_nothing() -> None:
    answer = {**CHAIRS, "objects": CHAIRS["objects"][3:]}  # an answer of before: no "selected"
    result = _result(parse_answer(json.dumps(answer)))
    assert result.selected == 0 and result.unmet is None
    assert result.detections[0].description == "green chair"
    not_found = _result(parse_answer(json.dumps({**answer, "found": False, "objects": []})))
    assert not_found.selected is None and not_found.unmet is None


def test_internvl_names_its_pick_and_what_is_unmet_on_lines_of_their_own() -> None:
    answer = parse_answer(
        "Target: chair\nReply: I found two chairs.\nSelected: 1\nUnmet: none\n"
        "<ref>chair</ref><box>[[10, 100, 100, 300], [400, 100, 500, 300]]</box>"
    )
    assert (answer.selected, answer.unmet) == (1, None)
    answer = parse_answer(
        "Target: mailbox\nReply: I found a mailbox.\nSelected: none\n"
        "Unmet: the mailbox I can see is blue, not red\n"
        "<ref>mailbox</ref><box>[[1, 2, 30, 40]]</box>"
    )
    assert answer.selected is None and answer.unmet == "the mailbox I can see is blue, not red"


def test_describe_asks_for_every_object_and_keeps_every_valid_box() -> None:
    call_config = config()
    call = prepare_describe(call_config, FRAME)
    body = json.loads(call.body)
    assert "Describe to a person what the robot sees" in body["messages"][0]["content"]
    assert body["response_format"]["json_schema"]["name"] == "scene_description"
    assert body["messages"][1]["content"][0]["type"] == "image_url"
    scene = finish_describe(call_config, call, completion_of(json.dumps(CHAIRS)), 0.5)
    assert [d.label for d in scene.objects] == ["chair", "mailbox", "chair"]
    assert scene.reply == "I have located two chairs." and scene.server_time_s == 0.5
    silent = finish_describe(call_config, call, completion_of('{"objects": []}'), 0.5)
    assert silent.objects == [] and silent.reply.startswith("I cannot make out anything")


@pytest.mark.parametrize("backend", list(Backend))
def test_choose_is_a_text_only_call_in_every_backend(backend: Backend) -> None:
    call_config = config(backend=backend)
    body = json.loads(prepare_choose(call_config, "I want to sit", ["sofa", "tv"]).body)
    user = body["messages"][1]
    assert "images" not in user and "image_url" not in json.dumps(user)
    assert "0: sofa\n1: tv" in json.dumps(user["content"]).replace("\\n", "\n")
    assert "which one of them the request refers to" in body["messages"][0]["content"]


@pytest.mark.parametrize(
    ("content", "index", "reply"),
    [
        ('{"index": 0, "reply": "The sofa."}', 0, "The sofa."),
        ('```json\n{"index": "1", "reply": "The tv."}\n```', 1, "The tv."),
        ("{'index': None, 'reply': 'None fits.'}", None, "None fits."),
        ('{"index": 5, "reply": "The fifth."}', None, "The fifth."),
        ('{"index": -1}', None, "None of those fits."),
        ('{"index": 1}', 1, "You mean the tv."),
    ],
)
def test_a_choice_is_read_within_the_options(content: str, index: int | None, reply: str) -> None:
    call_config = config()
    result = finish_choose(call_config, completion_of(content), ["sofa", "tv"], 0.1)
    assert (result.index, result.reply) == (index, reply)


def test_an_answer_that_is_no_choice_is_a_bad_answer() -> None:
    with pytest.raises(VlmError) as info:
        finish_choose(config(), completion_of("I think the sofa"), ["sofa"], 0.1)
    assert info.value.code is ErrorCode.VLM_BAD_ANSWER and "no choice JSON" in info.value.message


def completion_of(content: str) -> dict[str, Any]:
    return {"model": "qwen", "choices": [{"message": {"content": content}}]}
