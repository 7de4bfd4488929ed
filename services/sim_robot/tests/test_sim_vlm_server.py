"""The simulated VLM server through its HTTP API, on synthetic frames with known ground truth."""

from __future__ import annotations

import base64
import inspect
import io
import json
import threading
from typing import Any, cast

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from PIL import Image
from pydantic import ValidationError

from shared.boxes import BoxConvention, BoxFrame, smart_resize
from shared.messages import BBox
from sim_robot.config import SimSettings
from sim_robot.core.embedder import SentenceEmbedder, get_embedder
from sim_robot.core.ground_truth import FrameHistory, GroundTruthFrame, VisibleObject, thumbnail
from sim_robot.vlm_server import (
    DEFAULT_MODELS,
    Choice,
    TargetChooser,
    VlmServerSettings,
    compose_reply,
    create_app,
)

MODEL = "qwen2.5-vl-7b-instruct"
WIDTH, HEIGHT = 640, 480
PERSON = BBox(x_min=101, y_min=150, x_max=181, y_max=421)
MAILBOX = BBox(x_min=420, y_min=253, x_max=503, y_max=400)


def _scene(seed: int) -> np.ndarray:
    """Draw a floor, a wall with texture and two coloured boxes standing for person and mailbox."""
    rng = np.random.default_rng(seed)
    img = np.empty((HEIGHT, WIDTH, 3), np.uint8)
    img[:] = rng.integers(150, 230, size=3)
    img[300:] = (110, 95, 80)
    for box, colour in ((PERSON, (225, 170, 140)), (MAILBOX, (30, 60, 200))):
        img[int(box.y_min) : int(box.y_max), int(box.x_min) : int(box.x_max)] = colour
    return img


def _frame(img: np.ndarray, visible: tuple[VisibleObject, ...], stamp: float) -> GroundTruthFrame:
    return GroundTruthFrame(stamp, img.shape[1], img.shape[0], thumbnail(img), visible)


def _data_url(img: np.ndarray, fmt: str = "JPEG") -> str:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, fmt, **({"quality": 85} if fmt == "JPEG" else {}))
    mime = "jpeg" if fmt == "JPEG" else "png"
    return f"data:image/{mime};base64,{base64.b64encode(buf.getvalue()).decode()}"


def _body(url: str | None, text: str, **extra: Any) -> dict[str, Any]:
    content: list[dict[str, Any]] = []
    if url is not None:
        content.append({"type": "image_url", "image_url": {"url": url}})
    content.append({"type": "text", "text": f"Request: {text}"})
    return {
        "model": MODEL,
        "messages": [
            {"role": "system", "content": "Locate the object the user means. Answer in JSON."},
            {"role": "user", "content": content},
        ],
        **extra,
    }


def _answer(response: Any) -> dict[str, Any]:
    assert response.status_code == 200, response.text
    content = response.json()["choices"][0]["message"]["content"]
    assert content.startswith("```json\n") and content.endswith("\n```")
    answer: dict[str, Any] = json.loads(content[len("```json\n") : -len("\n```")])
    return answer


SCENE = _scene(1)
VISIBLE = (
    VisibleObject("person", 1, PERSON, 80 * 271, 4.4),
    VisibleObject("mailbox", 2, MAILBOX, 83 * 147, 4.9),
)


@pytest.fixture(scope="module")
def histories() -> list[FrameHistory]:
    bot1 = FrameHistory()
    bot1.add(_frame(SCENE, VISIBLE, 1.0))
    other = _scene(2)
    other[:, :, 0] = 0  # a clearly different frame in the same history
    bot1.add(_frame(other, (), 2.0))
    bot2 = FrameHistory()
    two_chairs = np.full((HEIGHT, WIDTH, 3), 60, np.uint8)
    two_chairs[200:400, 50:150] = 240
    two_chairs[220:380, 400:480] = 240
    bot2.add(
        _frame(
            two_chairs,
            (
                VisibleObject(
                    "chair", 1, BBox(x_min=400, y_min=220, x_max=480, y_max=380), 80 * 160, 5.0
                ),
                VisibleObject(
                    "chair", 2, BBox(x_min=50, y_min=200, x_max=150, y_max=400), 100 * 200, 3.0
                ),
            ),
            3.0,
        )
    )
    return [bot1, bot2]


WORLD_DESCRIPTIONS = {  # as in the exp2 world file
    "person": "a man standing upright, wearing a red shirt and dark blue trousers",
    "mailbox": "a blue mailbox on a grey post, for posting letters",
}


@pytest.fixture(scope="module")
def app(histories: list[FrameHistory]) -> FastAPI:
    return create_app(lambda: histories, VlmServerSettings())


@pytest.fixture(scope="module")
def client(app: FastAPI) -> TestClient:
    return TestClient(app)


@pytest.fixture(scope="module", params=["builtin", "builtin+world"])
def any_client(request: pytest.FixtureRequest, histories: list[FrameHistory]) -> TestClient:
    extra = WORLD_DESCRIPTIONS if request.param == "builtin+world" else {}
    return TestClient(create_app(lambda: histories, VlmServerSettings(descriptions=extra)))


@pytest.mark.parametrize(
    ("request_text", "target"),
    [
        ("I need to send a letter. Can you give me a way to send it?", "mailbox"),
        ("Reach the person", "person"),
        ("Find a male and reach him", "person"),
        ("My father is next to a mailbox. Can you take me to him?", "person"),
        ("Reach the mailbox", "mailbox"),
        ("You have to find a mailbox", "mailbox"),
    ],
)
def test_paper_requests_pick_the_paper_target(
    any_client: TestClient, request_text: str, target: str
) -> None:
    answer = _answer(
        any_client.post("/v1/chat/completions", json=_body(_data_url(SCENE), request_text))
    )
    assert answer["target"] == target
    assert answer["found"] is True
    assert target in answer["reply"]
    assert [o["label"] for o in answer["objects"]] == [target]


def test_replies_follow_the_paper_style(client: TestClient) -> None:
    url = _data_url(SCENE)
    direct = _answer(client.post("/v1/chat/completions", json=_body(url, "Reach the person")))
    assert direct["reply"] == "I have located the person."
    landmark = _answer(
        client.post(
            "/v1/chat/completions",
            json=_body(url, "My father is next to a mailbox. Can you take me to him?"),
        )
    )
    assert landmark["reply"] == "I found the person next to the mailbox."


def test_bbox_is_in_smart_resized_pixels_and_maps_back(client: TestClient) -> None:
    h_res, w_res = smart_resize(HEIGHT, WIDTH)
    assert (h_res, w_res) == (476, 644)
    for text, box in (("Reach the person", PERSON), ("Reach the mailbox", MAILBOX)):
        answer = _answer(client.post("/v1/chat/completions", json=_body(_data_url(SCENE), text)))
        x1, y1, x2, y2 = answer["objects"][0]["bbox_2d"]
        assert all(isinstance(v, int) for v in (x1, y1, x2, y2))
        back = (x1 * WIDTH / w_res, y1 * HEIGHT / h_res, x2 * WIDTH / w_res, y2 * HEIGHT / h_res)
        expected = (box.x_min, box.y_min, box.x_max, box.y_max)
        assert np.allclose(back, expected, atol=2.0), (back, expected)


def test_a_scaled_copy_gets_boxes_in_its_own_resized_pixels(client: TestClient) -> None:
    small = np.asarray(Image.fromarray(SCENE).resize((320, 240), Image.Resampling.BILINEAR))
    h_res, w_res = smart_resize(240, 320)
    assert (h_res, w_res) == (252, 308)
    answer = _answer(
        client.post("/v1/chat/completions", json=_body(_data_url(small), "Reach the person"))
    )
    x1, y1, x2, y2 = answer["objects"][0]["bbox_2d"]
    back = (x1 * WIDTH / w_res, y1 * HEIGHT / h_res, x2 * WIDTH / w_res, y2 * HEIGHT / h_res)
    assert np.allclose(back, (PERSON.x_min, PERSON.y_min, PERSON.x_max, PERSON.y_max), atol=2.0)


def test_every_instance_of_the_target_is_listed_left_to_right(client: TestClient) -> None:
    chairs = np.full((HEIGHT, WIDTH, 3), 60, np.uint8)
    chairs[200:400, 50:150] = 240
    chairs[220:380, 400:480] = 240
    answer = _answer(
        client.post("/v1/chat/completions", json=_body(_data_url(chairs), "I want to sit"))
    )
    assert answer["target"] == "chair" and answer["found"] is True
    assert "chair" in answer["reply"]
    assert [o["bbox_2d"][0] for o in answer["objects"]] == [50, 403]


@pytest.mark.parametrize(
    "request_text", ["Go to the microwave", "I need something to heat up my food"]
)
def test_absent_object_is_not_found(client: TestClient, request_text: str) -> None:
    answer = _answer(
        client.post("/v1/chat/completions", json=_body(_data_url(SCENE), request_text))
    )
    assert answer == {
        "target": "microwave",
        "found": False,
        "reply": "I cannot see a microwave: it is not visible from here.",
        "objects": [],
        "selected": None,
        "unmet": None,
    }


def test_unrelated_request_matches_nothing(client: TestClient) -> None:
    answer = _answer(
        client.post("/v1/chat/completions", json=_body(_data_url(SCENE), "Tell me a joke"))
    )
    assert answer["target"] is None and answer["found"] is False and answer["objects"] == []


def test_png_and_response_format_are_accepted(client: TestClient) -> None:
    schema = {"name": "locate", "schema": {"type": "object"}}
    for fmt in ({"type": "json_schema", "json_schema": schema}, {"type": "json_object"}):
        response = client.post(
            "/v1/chat/completions",
            json=_body(
                _data_url(SCENE, "PNG"),
                "Reach the mailbox",
                response_format=fmt,
                temperature=0.0,
                max_tokens=256,
            ),
        )
        assert response.status_code == 200, response.text
        # Constrained to JSON, the content is the bare object, as from a real server.
        answer = json.loads(response.json()["choices"][0]["message"]["content"])
        assert answer["target"] == "mailbox"


def test_response_has_the_openai_shape(client: TestClient) -> None:
    body = client.post(
        "/v1/chat/completions", json=_body(_data_url(SCENE), "Reach the person")
    ).json()
    assert body["object"] == "chat.completion"
    assert body["id"].startswith("chatcmpl-")
    assert body["model"] == MODEL
    assert isinstance(body["created"], int)
    (choice,) = body["choices"]
    assert choice["finish_reason"] == "stop"
    assert choice["message"]["role"] == "assistant"
    usage = body["usage"]
    # The image alone is (476 / 28) * (644 / 28) = 391 visual tokens.
    assert usage["prompt_tokens"] > 391 and usage["completion_tokens"] > 10
    assert usage["total_tokens"] == usage["prompt_tokens"] + usage["completion_tokens"]


def test_models_endpoint(client: TestClient) -> None:
    body = client.get("/v1/models").json()
    assert body["object"] == "list"
    assert [m["id"] for m in body["data"]] == [MODEL]
    assert body["data"][0]["object"] == "model"


def _error(response: Any, status: int) -> dict[str, Any]:
    assert response.status_code == status, response.text
    error: dict[str, Any] = response.json()["error"]
    assert set(error) == {"message", "type", "code"}
    return error


def test_unknown_image_is_422(client: TestClient) -> None:
    noise = np.random.default_rng(7).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    error = _error(
        client.post("/v1/chat/completions", json=_body(_data_url(noise), "Reach the person")), 422
    )
    assert "not from a recent simulated frame" in error["message"]


def test_missing_image_is_400(client: TestClient) -> None:
    error = _error(client.post("/v1/chat/completions", json=_body(None, "Reach the person")), 400)
    assert error["code"] == "missing_image"
    plain = {"model": MODEL, "messages": [{"role": "user", "content": "Reach the person"}]}
    assert _error(client.post("/v1/chat/completions", json=plain), 400)["code"] == "missing_image"


@pytest.mark.parametrize(
    ("payload", "code"),
    [
        (b"{not json", "invalid_request"),
        (b"[]", "invalid_request"),
        (json.dumps({"model": MODEL, "messages": []}).encode(), "invalid_request"),
        (json.dumps({"model": MODEL, "messages": [{"role": "robot"}]}).encode(), "invalid_request"),
    ],
)
def test_garbage_requests_are_400(client: TestClient, payload: bytes, code: str) -> None:
    response = client.post(
        "/v1/chat/completions", content=payload, headers={"content-type": "application/json"}
    )
    assert _error(response, 400)["code"] == code


@pytest.mark.parametrize(
    ("url", "code"),
    [
        ("https://example.com/frame.jpg", "invalid_image_url"),
        ("data:image/jpeg;base64,@@@not-base64@@@", "invalid_image"),
        ("data:image/jpeg;base64," + base64.b64encode(b"not an image").decode(), "invalid_image"),
    ],
)
def test_bad_images_are_400(client: TestClient, url: str, code: str) -> None:
    error = _error(client.post("/v1/chat/completions", json=_body(url, "Reach the person")), 400)
    assert error["code"] == code


def test_other_bad_requests(client: TestClient) -> None:
    url = _data_url(SCENE)
    wrong_model = {**_body(url, "Reach the person"), "model": "gpt-4o"}
    assert _error(client.post("/v1/chat/completions", json=wrong_model), 404)["code"] == (
        "model_not_found"
    )
    stream = _body(url, "Reach the person", stream=True)
    assert _error(client.post("/v1/chat/completions", json=stream), 400)["code"] == (
        "stream_unsupported"
    )
    no_text = _body(url, "")
    assert _error(client.post("/v1/chat/completions", json=no_text), 400)["code"] == (
        "missing_text"
    )
    bad_format = _body(url, "Reach the person", response_format={"type": "yaml"})
    _error(client.post("/v1/chat/completions", json=bad_format), 400)
    assert _error(client.get("/v1/completions"), 404)["code"] == "http_error"
    assert _error(client.get("/v1/chat/completions"), 405)["code"] == "http_error"


def test_cpu_work_runs_off_the_event_loop(app: FastAPI) -> None:
    (route,) = [
        r for r in app.routes if isinstance(r, APIRoute) and r.path == "/v1/chat/completions"
    ]
    # FastAPI runs plain (sync) endpoints in its thread pool.
    assert not inspect.iscoroutinefunction(route.endpoint)


def test_label_embeddings_are_cached() -> None:
    chooser = TargetChooser(get_embedder, VlmServerSettings())
    first = chooser.class_embeddings(["person", "mailbox"])
    again = chooser.class_embeddings(["mailbox", "person"])
    assert first["person"] is again["person"] and first["mailbox"] is again["mailbox"]
    # label, "label: description" and the description's phrases
    assert first["mailbox"].shape == (3, 384)


def test_warm_up_embeds_every_label_a_request_is_matched_against(
    caplog: pytest.LogCaptureFixture,
) -> None:
    encoded: list[list[str]] = []

    class Counting:
        def encode(self, texts: list[str]) -> np.ndarray:
            encoded.append(list(texts))
            return get_embedder().encode(texts)

    chooser = TargetChooser(lambda: cast(SentenceEmbedder, Counting()), VlmServerSettings())
    chooser.warm_up(["mailbox", "bus stop", " "])
    warmed = len(encoded)
    assert warmed == 1  # one batch: the built-in labels and the world's
    chooser.choose("Go to the bus stop", [], width=WIDTH)
    # The request's own text is all that is left to embed.
    assert encoded[warmed:] == [["Go to the bus stop"]]

    # A failing model is logged, not raised: requests try again.
    def no_model() -> SentenceEmbedder:
        raise RuntimeError("the model did not load")

    broken = TargetChooser(no_model, VlmServerSettings())
    broken.warm_up(["mailbox"])
    assert "warming up the target chooser failed" in caplog.text


def test_a_request_during_the_warm_up_waits_for_it_instead_of_embedding_again() -> None:
    encoded: list[list[str]] = []
    changed = threading.Condition()

    class Counting:
        def encode(self, texts: list[str]) -> np.ndarray:
            with changed:
                encoded.append(list(texts))
                changed.notify_all()
                if len(encoded) == 1:
                    # The warm-up's batch: held until the request has come, and a while
                    # longer, in which the request must not embed the labels itself.
                    changed.wait_for(lambda: len(encoded) >= 2, timeout=10.0)
                    changed.wait_for(lambda: len(encoded) >= 3, timeout=0.5)
            return get_embedder().encode(texts)

    chooser = TargetChooser(lambda: cast(SentenceEmbedder, Counting()), VlmServerSettings())
    warm_up = threading.Thread(target=chooser.warm_up, args=(["mailbox"],))
    warm_up.start()
    with changed:
        assert changed.wait_for(lambda: len(encoded) == 1, timeout=10.0)
    choice = chooser.choose("Go to the mailbox", [], width=WIDTH)
    warm_up.join(timeout=10.0)
    assert choice.target == "mailbox"
    assert len(encoded) == 2 and encoded[1] == ["Go to the mailbox"]


@pytest.mark.parametrize(
    ("request_text", "target", "reply"),
    [
        ("Go next to the mailbox", "mailbox", "I have located the mailbox."),
        ("Walk to the person near the mailbox", "person", "I found the person near the mailbox."),
        ("Go to the mailbox beside the man", "mailbox", "I have located the mailbox."),
    ],
)
def test_spatial_references(client: TestClient, request_text: str, target: str, reply: str) -> None:
    answer = _answer(
        client.post("/v1/chat/completions", json=_body(_data_url(SCENE), request_text))
    )
    assert (answer["target"], answer["reply"]) == (target, reply)


def test_without_builtin_classes_an_absent_object_matches_nothing(
    histories: list[FrameHistory],
) -> None:
    settings = VlmServerSettings(descriptions=WORLD_DESCRIPTIONS, builtin_descriptions=False)
    client = TestClient(create_app(lambda: histories, settings))
    answer = _answer(
        client.post("/v1/chat/completions", json=_body(_data_url(SCENE), "Go to the microwave"))
    )
    assert answer["target"] is None and answer["found"] is False and answer["objects"] == []


def test_smart_resize_matches_qwen_vl_utils() -> None:
    assert smart_resize(480, 640) == (476, 644)
    assert smart_resize(1080, 1920) == (1092, 1932)
    assert smart_resize(20, 20) == (56, 56)  # below min_pixels: scaled up
    h, w = smart_resize(10000, 10000)  # above max_pixels: scaled down
    assert h * w <= 12845056 and h % 28 == 0 and w % 28 == 0
    assert smart_resize(480, 640, max_pixels=256 * 28 * 28) == (364, 504)
    with pytest.raises(ValueError):
        smart_resize(10, 3000)


# ---------------------------------------------------------------- conventions

SCENE_URL = _data_url(SCENE)


@pytest.fixture(scope="module")
def chooser() -> TargetChooser:
    """One chooser for every app with the default descriptions: its embeddings are reused."""
    return TargetChooser(get_embedder, VlmServerSettings())


def _app(
    histories: list[FrameHistory], chooser: TargetChooser, **settings: Any
) -> tuple[TestClient, VlmServerSettings]:
    server_settings = VlmServerSettings(**settings)
    app = create_app(lambda: histories, server_settings, chooser)
    return TestClient(app), server_settings


def _post(client: TestClient, text: str, model: str = MODEL) -> dict[str, Any]:
    body = _body(SCENE_URL, text)
    body["model"] = model
    return _answer(client.post("/v1/chat/completions", json=body))


@pytest.mark.parametrize("convention", list(BoxConvention))
def test_every_convention_writes_its_key_and_frame(
    histories: list[FrameHistory], chooser: TargetChooser, convention: BoxConvention
) -> None:
    client, settings = _app(histories, chooser, convention=convention)
    answer = _post(client, "Reach the mailbox", model=settings.served_model)
    (obj,) = answer["objects"]
    assert set(obj) == {convention.key, "label", "description"}
    values = obj[convention.key]
    assert all(isinstance(v, int) for v in values) is convention.integral
    back = BoxFrame(convention, WIDTH, HEIGHT).to_source(values)
    expected = (MAILBOX.x_min, MAILBOX.y_min, MAILBOX.x_max, MAILBOX.y_max)
    assert np.allclose(back, expected, atol=1.0), (back, expected)


def test_gemini_answers_y_first_under_box_2d(
    histories: list[FrameHistory], chooser: TargetChooser
) -> None:
    client, _ = _app(histories, chooser, convention="gemini")
    answer = _post(client, "Reach the person", model="gemini-2.5-flash")
    # PERSON: x 101..181, y 150..421 -> ymin 150/480, xmin 101/640, ymax 421/480, xmax 181/640
    assert answer["objects"] == [
        {"box_2d": [313, 158, 877, 283], "label": "person", "description": "person"}
    ]


def test_each_convention_is_served_as_its_model() -> None:
    assert {c: VlmServerSettings(convention=c).served_model for c in BoxConvention} == (
        DEFAULT_MODELS
    )
    assert DEFAULT_MODELS[BoxConvention.QWEN25] == MODEL
    named = VlmServerSettings(convention="qwen3", model="Qwen/Qwen3-VL-8B-Instruct")
    assert named.served_model == "Qwen/Qwen3-VL-8B-Instruct"


def test_sim_settings_take_the_vlm_settings_from_the_environment(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("LANGNAV_SIM_VLM__CONVENTION", "gemini")
    monkeypatch.setenv("LANGNAV_SIM_VLM__BOX_JITTER_PX", "2.5")
    monkeypatch.setenv("LANGNAV_SIM_VLM__MISS_RATE", "0.1")
    monkeypatch.setenv("LANGNAV_SIM_VLM__SEED", "7")
    vlm = SimSettings().vlm
    assert vlm.convention is BoxConvention.GEMINI and vlm.served_model == "gemini-2.5-flash"
    assert (vlm.box_jitter_px, vlm.miss_rate, vlm.seed) == (2.5, 0.1, 7)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"convention": "yolo"},
        {"miss_rate": 1.5},
        {"miss_rate": -0.1},
        {"box_jitter_px": -1.0},
        {"box_jitter_px": float("inf")},
        {"seed": -1},
    ],
)
def test_bad_vlm_server_settings_are_refused(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValidationError):
        VlmServerSettings(**kwargs)


# ---------------------------------------------------------------- imperfection


def _person_boxes(client: TestClient, count: int, model: str = MODEL) -> np.ndarray:
    boxes = [
        _post(client, "Reach the person", model)["objects"][0]["bbox_2d"] for _ in range(count)
    ]
    return np.array(boxes, dtype=np.float64)


def test_box_jitter_is_gaussian_seeded_and_in_source_pixels(
    histories: list[FrameHistory], chooser: TargetChooser
) -> None:
    first = _person_boxes(_app(histories, chooser, box_jitter_px=4.0, seed=42)[0], 20)
    again = _person_boxes(_app(histories, chooser, box_jitter_px=4.0, seed=42)[0], 20)
    assert np.array_equal(first, again)  # the seed fixes the draws
    other = _person_boxes(_app(histories, chooser, box_jitter_px=4.0, seed=43)[0], 3)
    assert not np.array_equal(first[:3], other)
    h_res, w_res = smart_resize(HEIGHT, WIDTH)
    source = first * np.array([WIDTH / w_res, HEIGHT / h_res] * 2)
    errors = source - np.array([PERSON.x_min, PERSON.y_min, PERSON.x_max, PERSON.y_max])
    # 80 draws of N(0, 4) plus rounding to the resized pixel grid.
    assert 2.5 < errors.std() < 6.0, errors.std()
    assert abs(errors.mean()) < 1.5


def test_jittered_boxes_stay_inside_the_image(
    histories: list[FrameHistory], chooser: TargetChooser
) -> None:
    client, settings = _app(histories, chooser, convention="pixels", box_jitter_px=400.0, seed=1)
    for x1, y1, x2, y2 in _person_boxes(client, 8, settings.served_model):
        assert 0 <= x1 < x2 <= WIDTH and 0 <= y1 < y2 <= HEIGHT


def test_miss_rate_answers_not_visible(
    histories: list[FrameHistory], chooser: TargetChooser
) -> None:
    always, _ = _app(histories, chooser, miss_rate=1.0)
    assert _post(always, "Reach the person") == {
        "target": "person",
        "found": False,
        "reply": "I cannot see a person: it is not visible from here.",
        "objects": [],
        "selected": None,
        "unmet": None,
    }

    def run() -> list[bool]:
        client, _ = _app(histories, chooser, miss_rate=0.5, seed=5)
        return [bool(_post(client, "Reach the person")["found"]) for _ in range(12)]

    first = run()
    assert 1 <= sum(first) <= 11  # both outcomes happen
    assert run() == first  # and the seed fixes which


# ---------------------------------------------------------------- replies


@pytest.mark.parametrize(
    ("request_text", "reply"),
    [
        ("Reach the person", "I have located the person."),
        ("Find a male and reach him", "I found a person on the left side of the image."),
        (
            "My father is next to a mailbox. Can you take me to him?",
            "I found the person next to the mailbox.",
        ),
        ("Reach the mailbox", "I have located the mailbox."),
        (
            "I need to send a letter. Can you give me a way to send it?",
            "You can send the letter by placing it in the mailbox.",
        ),
        ("You have to find a mailbox", "I found a mailbox."),
    ],
)
def test_replies_of_the_papers_experiment_2(
    client: TestClient, request_text: str, reply: str
) -> None:
    assert _post(client, request_text)["reply"] == reply


def test_replies_count_several_instances_and_tell_them_apart_by_side(client: TestClient) -> None:
    chairs = np.full((HEIGHT, WIDTH, 3), 60, np.uint8)
    chairs[200:400, 50:150] = 240
    chairs[220:380, 400:480] = 240

    def reply(text: str) -> str:
        body = _body(_data_url(chairs), text)
        return str(_answer(client.post("/v1/chat/completions", json=body))["reply"])

    # The image carries no depth: which one is nearest is not the VLM's to say.
    both = "a chair on the left side of the image and a chair on the right side of the image."
    assert reply("I want to sit") == f"You can sit on the chair. Two chairs are in view: {both}"
    assert reply("Reach the chair") == f"I have located two chairs: {both}"
    assert reply("Find a chair") == f"I found two chairs: {both}"
    assert reply("Reach the chair on the right") == (
        "I have located the chair on the right side of the image."
    )


def _seen(label: str, x_min: float, distance: float = 3.0) -> VisibleObject:
    return VisibleObject(
        label, 1, BBox(x_min=x_min, y_min=100, x_max=x_min + 40, y_max=200), 1, distance
    )


@pytest.mark.parametrize(
    ("text", "choice", "reply"),
    [
        (
            "I need something to heat up my food",
            Choice("microwave", (_seen("microwave", 300),), 0.6),
            "You can heat up your food in the microwave.",
        ),
        (
            "I am hungry",
            Choice("microwave", (_seen("microwave", 300),), 0.5),
            "You can heat it up in the microwave.",
        ),
        (
            "I have to catch a bus",
            Choice("bus stop", (_seen("bus stop", 500),), 0.6),
            "You can catch a bus at the bus stop.",
        ),
        (
            "Where can I throw this can?",
            Choice("recycling bin", (_seen("recycling bin", 580),), 0.5),
            "I found a recycling bin on the right side of the image.",
        ),
        (
            "Take me to my dad",
            Choice("person", (_seen("person", 300), _seen("person", 10, 5.0)), 0.5),
            "I found two people: a person in the centre of the image and a person on the left "
            "side of the image.",
        ),
        (
            "Tell me a joke",
            Choice(None, (), 0.1),
            "I could not find anything in view that matches your request.",
        ),
        (
            "Find an apple",
            Choice("apple", (), 0.7, named=True),
            "I cannot see an apple: it is not visible from here.",
        ),
    ],
)
def test_compose_reply(text: str, choice: Choice, reply: str) -> None:
    assert compose_reply(text, choice, WIDTH) == reply


# ---------------------------------------------------------------- structured output fields


@pytest.mark.parametrize(
    "extra",
    [
        {"structured_outputs": {"json": {"type": "object"}}},
        {"guided_json": {"type": "object"}},
        {"response_format": {"type": "json_object", "schema": {"type": "object"}}},
    ],
    ids=["vllm", "vllm-old", "llamacpp"],
)
def test_every_servers_structured_output_field_gives_bare_json(
    client: TestClient, extra: dict[str, Any]
) -> None:
    response = client.post(
        "/v1/chat/completions", json=_body(_data_url(SCENE), "Reach the mailbox", **extra)
    )
    assert response.status_code == 200, response.text
    assert json.loads(response.json()["choices"][0]["message"]["content"])["target"] == "mailbox"


# ---------------------------------------------------------------- Ollama


def _ollama_body(image: str | None, text: str, **extra: Any) -> dict[str, Any]:
    user: dict[str, Any] = {"role": "user", "content": f"Request: {text}"}
    if image is not None:
        user["images"] = [image]
    return {
        "model": MODEL,
        "messages": [{"role": "system", "content": "Locate the object."}, user],
        **extra,
    }


def _b64(img: np.ndarray) -> str:
    return _data_url(img).split(",", 1)[1]


def test_ollama_chat_answers_like_ollama(client: TestClient) -> None:
    schema = {"type": "object"}
    response = client.post(
        "/api/chat",
        json=_ollama_body(
            _b64(SCENE),
            "I need to send a letter",
            stream=False,
            format=schema,
            options={"temperature": 0, "num_predict": 256},
        ),
    )
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["model"] == MODEL and body["done"] is True and body["done_reason"] == "stop"
    assert body["created_at"].endswith("Z")
    assert body["message"]["role"] == "assistant"
    assert body["prompt_eval_count"] > 391 and body["eval_count"] > 10
    assert body["total_duration"] >= body["eval_duration"] > 0
    answer = json.loads(body["message"]["content"])  # format given: bare JSON
    assert answer["target"] == "mailbox" and answer["found"] is True
    x1, y1, _, _ = answer["objects"][0]["bbox_2d"]
    h_res, w_res = smart_resize(HEIGHT, WIDTH)
    assert (x1 * WIDTH / w_res, y1 * HEIGHT / h_res) == pytest.approx(
        (MAILBOX.x_min, MAILBOX.y_min), abs=1.0
    )


def test_ollama_chat_without_format_is_fenced_and_accepts_data_urls(client: TestClient) -> None:
    response = client.post(
        "/api/chat", json=_ollama_body(_data_url(SCENE), "Reach the person", stream=False)
    )
    assert response.status_code == 200, response.text
    content = response.json()["message"]["content"]
    assert content.startswith("```json\n")


def _ollama_error(response: Any, status: int) -> str:
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and isinstance(body["error"], str)
    return str(body["error"])


def test_ollama_errors_have_ollamas_shape(client: TestClient) -> None:
    image = _b64(SCENE)
    streamed = client.post("/api/chat", json=_ollama_body(image, "Reach the person"))
    assert '"stream": false' in _ollama_error(streamed, 400)
    wrong = client.post(
        "/api/chat", json={**_ollama_body(image, "Reach the person", stream=False), "model": "x"}
    )
    assert _ollama_error(wrong, 404) == 'model "x" not found, try pulling it first'
    no_image = client.post("/api/chat", json=_ollama_body(None, "Reach the person", stream=False))
    assert "no images" in _ollama_error(no_image, 400)
    garbage = client.post(
        "/api/chat", content=b"{nope", headers={"content-type": "application/json"}
    )
    assert "invalid chat request" in _ollama_error(garbage, 400)
    bad_b64 = client.post("/api/chat", json=_ollama_body("@@@", "Reach the person", stream=False))
    assert "base64" in _ollama_error(bad_b64, 400)


def test_ollama_tags_lists_the_model(client: TestClient) -> None:
    (entry,) = client.get("/api/tags").json()["models"]
    assert entry["name"] == entry["model"] == MODEL
    assert entry["modified_at"].endswith("Z")


@pytest.mark.parametrize("shape", [(480, 640), (960, 1280), (476, 644), (61, 81)])
def test_thumbnail_is_the_grey_block_means(shape: tuple[int, int]) -> None:
    # Both paths (equal blocks, uneven blocks) against the definition, block by block.
    rgb = np.random.default_rng(7).integers(0, 256, (*shape, 3), dtype=np.uint8)
    thumb = thumbnail(rgb)
    assert thumb.shape == (60, 80) and thumb.dtype == np.float32
    ys = (np.arange(61) * shape[0]) // 60
    xs = (np.arange(81) * shape[1]) // 80
    grey = rgb.astype(np.float64).mean(axis=2)
    expected = np.array(
        [[grey[ys[i] : ys[i + 1], xs[j] : xs[j + 1]].mean() for j in range(80)] for i in range(60)]
    )
    np.testing.assert_allclose(thumb, expected, rtol=0, atol=1e-3)
