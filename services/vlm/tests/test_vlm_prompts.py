"""Model families: the guess from a model name, the prompt per family and convention, schema."""

from __future__ import annotations

import pytest

from shared.boxes import BoxConvention
from vlm.prompts import ModelFamily, answer_schema, guess_family, system_prompt, user_text


@pytest.mark.parametrize(
    ("model", "family"),
    [
        ("qwen2.5-vl-7b-instruct", ModelFamily.QWEN25),
        ("Qwen/Qwen2.5-VL-72B-Instruct-AWQ", ModelFamily.QWEN25),
        ("qwen2.5vl:7b", ModelFamily.QWEN25),  # Ollama's tag
        ("Qwen2_5-VL-7B-Instruct-Q4_K_M.gguf", ModelFamily.QWEN25),
        ("Qwen/Qwen3-VL-8B-Instruct", ModelFamily.QWEN3),
        ("qwen3-vl:8b", ModelFamily.QWEN3),
        ("Qwen/Qwen3-VL-30B-A3B-Thinking-FP8", ModelFamily.QWEN3),
        ("Qwen/Qwen2-VL-7B-Instruct", ModelFamily.QWEN3),
        ("OpenGVLab/InternVL3-8B", ModelFamily.INTERNVL),
        ("internvl2_5-8b-mpo", ModelFamily.INTERNVL),
        ("gemini-2.5-flash", ModelFamily.GEMINI),
        ("models/gemini-2.0-flash", ModelFamily.GEMINI),
        ("gpt-4o", ModelFamily.GENERIC),
        ("llava:13b", ModelFamily.GENERIC),
        ("qwen3:8b", ModelFamily.GENERIC),  # a text-only Qwen3: nothing to box with
    ],
)
def test_guess_family_from_model_names(model: str, family: ModelFamily) -> None:
    assert guess_family(model) is family


def test_each_family_has_its_default_convention() -> None:
    assert {f: f.default_convention for f in ModelFamily} == {
        ModelFamily.QWEN25: BoxConvention.QWEN25,
        ModelFamily.QWEN3: BoxConvention.QWEN3,
        ModelFamily.GEMINI: BoxConvention.GEMINI,
        ModelFamily.INTERNVL: BoxConvention.QWEN3,
        ModelFamily.GENERIC: BoxConvention.NORMALIZED,
    }
    assert [f for f in ModelFamily if not f.answers_json] == [ModelFamily.INTERNVL]


@pytest.mark.parametrize(
    ("family", "convention", "phrases"),
    [
        (
            ModelFamily.QWEN25,
            BoxConvention.QWEN25,
            ['"bbox_2d": [x1, y1, x2, y2]', "absolute pixel coordinates of the image you see"],
        ),
        (
            ModelFamily.QWEN3,
            BoxConvention.QWEN3,
            ['"bbox_2d": [x1, y1, x2, y2]', "relative coordinates from 0 to 1000"],
        ),
        (
            ModelFamily.GEMINI,
            BoxConvention.GEMINI,
            ['"box_2d": [ymin, xmin, ymax, xmax]', "normalized to 0-1000"],
        ),
        (
            ModelFamily.GENERIC,
            BoxConvention.NORMALIZED,
            ['"bbox_2d": [x1, y1, x2, y2]', "from 0.0 to 1.0"],
        ),
        (
            ModelFamily.GENERIC,
            BoxConvention.PIXELS,
            ['"bbox_2d": [x1, y1, x2, y2]', "in pixels of the 640x480 image"],
        ),
        (
            ModelFamily.INTERNVL,
            BoxConvention.QWEN3,
            [
                "Target: <label",
                "Reply: <one short sentence",
                "<ref><label></ref><box>[[x1, y1, x2, y2]]</box>",
                "relative coordinates from 0 to 1000",
                "no <ref> or <box>",
            ],
        ),
    ],
)
def test_prompt_per_family_and_convention(
    family: ModelFamily, convention: BoxConvention, phrases: list[str]
) -> None:
    prompt = system_prompt(family, convention, width=640, height=480)
    for phrase in [*phrases, "contextual request", "not visible", "several match"]:
        assert phrase in prompt, phrase
    assert ("JSON" in prompt) is family.answers_json


def test_user_text_is_the_agreed_request_line() -> None:
    assert user_text("Reach the person") == "Request: Reach the person"


@pytest.mark.parametrize("convention", list(BoxConvention))
def test_schema_uses_the_convention_key(convention: BoxConvention) -> None:
    schema = answer_schema(convention)
    assert schema["required"] == ["target", "found", "reply", "objects", "selected", "unmet"]
    item = schema["properties"]["objects"]["items"]
    assert set(item["properties"]) == {convention.key, "label", "description"}
    assert item["properties"][convention.key]["minItems"] == 4
    assert schema["additionalProperties"] is False and item["additionalProperties"] is False
