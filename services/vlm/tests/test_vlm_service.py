"""The locate queryable on an InMemoryBus, with the real client and a real local HTTP server."""

from __future__ import annotations

import base64
import io
import json
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from PIL import Image

from shared import keys
from shared.bus import BusError, query_model
from shared.memory_bus import InMemoryBus
from shared.messages import (
    ChooseQuery,
    ChooseResult,
    DescribeQuery,
    ErrorCode,
    LocateQuery,
    LocateResult,
    SceneDescription,
    encode,
)
from shared.ros.codec import RosCodec
from shared.ros.images import compressed_image, depth_image, rgb_image
from tooling.fake_vlm import FakeVlmServer
from vlm.adapters.abort import AbortReason
from vlm.adapters.queryables import Cancellations, serve_vlm
from vlm.adapters.vlm_client import VlmClient
from vlm.config import VlmSettings

CODEC = RosCodec()
STAMP = {"sec": 1700000000, "nanosec": 5}
FRAME = np.zeros((480, 640, 3), dtype=np.uint8)
FRAME[240:, 320:] = (200, 30, 30)
PERSON_ANSWER = json.dumps(
    {
        "target": "person",
        "found": True,
        "reply": "I have located the person.",
        "objects": [
            {"bbox_2d": [322, 238, 644, 476], "label": "person"},
            {"bbox_2d": [0, 0, 161, 119], "label": "person"},
        ],
    }
)


@pytest.fixture
def bus(vlm_server: FakeVlmServer) -> Iterator[InMemoryBus]:
    memory = InMemoryBus()
    settings = VlmSettings(base_url=vlm_server.base_url, timeout_s=5.0, retry_backoff_s=0.01)
    with VlmClient(settings) as client:
        served = serve_vlm(memory, client, CODEC)
        yield memory
        served.close()
    memory.close()


def rgb_payload(pixels: np.ndarray = FRAME) -> bytes:
    return CODEC.encode(rgb_image(CODEC, pixels, STAMP, "camera_color_optical_frame"))


QUERY = encode(LocateQuery(request_id="r1", text="Reach the person"))


def locate(bus: InMemoryBus, payload: bytes, attachment: bytes | None = QUERY) -> LocateResult:
    return query_model(
        bus,
        keys.vlm_locate(),
        LocateResult,
        payload,
        attachment=attachment,
        timeout=10.0,
        service="vlm",
    )


def error_of(bus: InMemoryBus, payload: bytes, attachment: bytes | None) -> tuple[ErrorCode, str]:
    with pytest.raises(BusError) as info:
        locate(bus, payload, attachment)
    return info.value.error.code, info.value.error.message


def test_locate_over_the_bus(vlm_server: FakeVlmServer, bus: InMemoryBus) -> None:
    vlm_server.content = PERSON_ANSWER
    result = locate(bus, rgb_payload())
    assert result.found and result.target == "person"
    assert len(result.detections) == 2
    assert result.detections[0].bbox.x_min == pytest.approx(320.0)
    assert result.detections[1].bbox.y_max == pytest.approx(120.0)
    assert result.server_time_s > 0
    text = vlm_server.requests[0]["messages"][1]["content"][1]["text"]
    assert text == "Request: Reach the person"


def test_bgr_frames_are_sent_as_rgb(vlm_server: FakeVlmServer, bus: InMemoryBus) -> None:
    vlm_server.content = PERSON_ANSWER
    image = rgb_image(CODEC, FRAME[:, :, ::-1], STAMP, "camera_color_optical_frame")
    image.encoding = "bgr8"
    assert locate(bus, CODEC.encode(image)).found


def test_garbage_payload_is_invalid_request(bus: InMemoryBus) -> None:
    code, message = error_of(bus, b"\x00\x01not cdr", QUERY)
    assert code is ErrorCode.INVALID_REQUEST
    assert "sensor_msgs/Image" in message


def test_depth_payload_is_invalid_request(bus: InMemoryBus) -> None:
    depth = depth_image(CODEC, np.ones((480, 640), np.float32), STAMP, "cam", "16UC1")
    code, message = error_of(bus, CODEC.encode(depth), QUERY)
    assert code is ErrorCode.INVALID_REQUEST and "depth" in message


def test_missing_attachment_is_invalid_request(bus: InMemoryBus) -> None:
    code, message = error_of(bus, rgb_payload(), None)
    assert code is ErrorCode.INVALID_REQUEST and "missing LocateQuery" in message


@pytest.mark.parametrize(
    "attachment",
    [b"not json", b'{"request_id": "r1"}', b'{"request_id": "r1", "text": "x", "extra": 1}'],
)
def test_bad_attachment_is_invalid_request(bus: InMemoryBus, attachment: bytes) -> None:
    code, message = error_of(bus, rgb_payload(), attachment)
    assert code is ErrorCode.INVALID_REQUEST and "not a LocateQuery" in message


def test_empty_text_is_invalid_request(bus: InMemoryBus) -> None:
    code, _ = error_of(bus, rgb_payload(), encode(LocateQuery(request_id="r", text="  ")))
    assert code is ErrorCode.INVALID_REQUEST


def test_vlm_errors_travel_with_their_code(vlm_server: FakeVlmServer, bus: InMemoryBus) -> None:
    vlm_server.content = "no idea"
    code, message = error_of(bus, rgb_payload(), QUERY)
    assert code is ErrorCode.VLM_BAD_ANSWER and "'no idea'" in message
    vlm_server.status = 503
    vlm_server.raw_body = b"overloaded"
    code, message = error_of(bus, rgb_payload(), QUERY)
    assert code is ErrorCode.VLM_UNAVAILABLE
    assert message == "VLM server answered HTTP 503: overloaded (after 3 attempts)"


def test_unreachable_server_over_the_bus(closed_port: int) -> None:
    memory = InMemoryBus()
    settings = VlmSettings(
        base_url=f"http://127.0.0.1:{closed_port}/v1", timeout_s=5.0, max_retries=0
    )
    with VlmClient(settings) as client:
        served = serve_vlm(memory, client, CODEC)
        try:
            code, message = error_of(memory, rgb_payload(), QUERY)
        finally:
            served.close()
            memory.close()
    assert code is ErrorCode.VLM_UNAVAILABLE and "unreachable" in message


COMPRESSED_QUERY = encode(LocateQuery(request_id="r2", text="Reach the person", compressed=True))


def compressed_payload(data: bytes) -> bytes:
    return CODEC.encode(
        compressed_image(
            CODEC, data, "rgb8; jpeg compressed bgr8", STAMP, "camera_color_optical_frame"
        )
    )


@pytest.mark.parametrize("fmt", ["JPEG", "PNG"])
def test_a_compressed_frame_goes_to_the_server_as_the_robot_encoded_it(
    vlm_server: FakeVlmServer, bus: InMemoryBus, fmt: str
) -> None:
    vlm_server.content = PERSON_ANSWER
    buffer = io.BytesIO()
    Image.fromarray(FRAME).save(buffer, format=fmt)
    data = buffer.getvalue()
    result = locate(bus, compressed_payload(data), COMPRESSED_QUERY)
    # The boxes are mapped with the size read from the image's header (640x480).
    assert result.found and result.detections[0].bbox.x_min == pytest.approx(320.0)
    url = vlm_server.requests[0]["messages"][1]["content"][0]["image_url"]["url"]
    assert url == f"data:image/{fmt.lower()};base64,{base64.b64encode(data).decode()}"


def test_a_compressed_payload_that_is_no_image_is_invalid_request(bus: InMemoryBus) -> None:
    code, message = error_of(bus, compressed_payload(b"GIF89a..."), COMPRESSED_QUERY)
    assert code is ErrorCode.INVALID_REQUEST
    assert "sensor_msgs/CompressedImage" in message and "neither JPEG nor PNG" in message
    code, message = error_of(bus, rgb_payload(), COMPRESSED_QUERY)  # a raw Image, flagged wrong
    assert code is ErrorCode.INVALID_REQUEST and "CompressedImage" in message
    depth = CODEC.encode(
        compressed_image(CODEC, b"\x89PNG....", "16UC1; compressedDepth png", STAMP, "cam")
    )
    code, message = error_of(bus, depth, COMPRESSED_QUERY)
    assert code is ErrorCode.INVALID_REQUEST and "is a depth image" in message


# ---------------------------------------------------------------- cancels


def test_a_cancel_abandons_the_locate_in_flight(
    vlm_server: FakeVlmServer, bus: InMemoryBus
) -> None:
    vlm_server.hold = True
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending = pool.submit(error_of, bus, rgb_payload(), QUERY)
        assert vlm_server.wait_in_flight(1)
        started = time.monotonic()
        bus.publish(keys.vlm_cancel("r1"), b"")
        code, message = pending.result(timeout=5)
    assert code is ErrorCode.INTERRUPTED and "cancelled" in message
    assert time.monotonic() - started < 5.0  # not the server's hold


def test_a_locate_after_its_cancel_is_answered_without_a_call(
    vlm_server: FakeVlmServer, bus: InMemoryBus
) -> None:
    vlm_server.content = PERSON_ANSWER
    bus.publish(keys.vlm_cancel("r1"), b"")
    code, _ = error_of(bus, rgb_payload(), QUERY)
    assert code is ErrorCode.INTERRUPTED
    assert vlm_server.requests == []
    # Other requests are not touched.
    other = encode(LocateQuery(request_id="r2", text="Reach the person"))
    assert locate(bus, rgb_payload(), other).found


def test_a_cancel_on_a_key_that_names_no_request_is_ignored(
    vlm_server: FakeVlmServer, bus: InMemoryBus, caplog: pytest.LogCaptureFixture
) -> None:
    vlm_server.content = PERSON_ANSWER
    bus.publish(f"{keys.vlm_cancel('r1').rsplit('/', 1)[0]}/not an id", b"")
    assert "not a request id" in caplog.text
    assert locate(bus, rgb_payload()).found


def test_cancellations_forget_each_locate_when_it_ends() -> None:
    cancellations = Cancellations()
    with cancellations.track("r1") as first, cancellations.track("r1") as second:
        assert cancellations.cancel("r1") == 2
        assert first.reason is second.reason is AbortReason.CANCELED
    with cancellations.track("r2") as abort:
        assert abort.reason is None
    assert cancellations.cancel("r2") == 0  # it ended: nothing left to abandon
    with cancellations.track("r2") as late:
        assert late.reason is AbortReason.CANCELED  # but a late one for r2 is refused


# ---------------------------------------------------------------- describe and choose

SCENE_ANSWER = json.dumps(
    {
        "reply": "I can see a red chair on the right and a person at the top left.",
        "objects": [
            {"bbox_2d": [322, 238, 644, 476], "label": "chair", "description": "red chair"},
            {"bbox_2d": [0, 0, 161, 119], "label": "person", "description": "a man"},
        ],
    }
)


def describe(bus: InMemoryBus, payload: bytes, attachment: bytes | None) -> SceneDescription:
    return query_model(
        bus,
        keys.vlm_describe(),
        SceneDescription,
        payload,
        attachment=attachment,
        timeout=10.0,
        service="vlm",
    )


def choose(bus: InMemoryBus, payload: bytes) -> ChooseResult:
    return query_model(bus, keys.vlm_choose(), ChooseResult, payload, timeout=10.0, service="vlm")


def test_describe_over_the_bus(vlm_server: FakeVlmServer, bus: InMemoryBus) -> None:
    vlm_server.content = SCENE_ANSWER
    scene = describe(bus, rgb_payload(), encode(DescribeQuery(request_id="r1")))
    assert scene.reply.startswith("I can see a red chair")
    assert [(d.label, d.description) for d in scene.objects] == [
        ("chair", "red chair"),
        ("person", "a man"),
    ]
    assert scene.objects[0].bbox.x_min == pytest.approx(320.0)
    schema = vlm_server.requests[0]["response_format"]["json_schema"]
    assert schema["name"] == "scene_description"
    assert "image_url" in vlm_server.requests[0]["messages"][1]["content"][0]


def test_describe_needs_its_query_and_a_colour_frame(bus: InMemoryBus) -> None:
    for payload, attachment, expected in [
        (rgb_payload(), None, "missing DescribeQuery attachment"),
        (rgb_payload(), b'{"request_id": 3}', "not a DescribeQuery"),
        (b"\x00garbage", encode(DescribeQuery(request_id="r1")), "sensor_msgs/Image"),
    ]:
        with pytest.raises(BusError) as info:
            describe(bus, payload, attachment)
        assert info.value.error.code is ErrorCode.INVALID_REQUEST
        assert expected in info.value.error.message


def test_choose_over_the_bus_is_text_only(vlm_server: FakeVlmServer, bus: InMemoryBus) -> None:
    vlm_server.content = '{"index": 1, "reply": "You mean the sofa."}'
    query = ChooseQuery(request_id="r1", text="I want to watch TV", options=["chair", "sofa"])
    result = choose(bus, encode(query))
    assert (result.index, result.reply) == (1, "You mean the sofa.")
    [message] = [m for m in vlm_server.requests[0]["messages"] if m["role"] == "user"]
    assert message["content"] == [
        {"type": "text", "text": "Request: I want to watch TV\nObjects:\n0: chair\n1: sofa"}
    ]
    vlm_server.content = '{"index": 7, "reply": "The seventh."}'  # no such option
    assert choose(bus, encode(query)).index is None


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        (b"not json", "payload is not a ChooseQuery"),
        (b'{"request_id": "r1", "text": "x", "options": []}', "options"),
        (b'{"request_id": "r1", "text": " ", "options": ["a"]}', "the request text is empty"),
        (b'{"request_id": "r1", "text": "x", "options": ["a", " "]}', "option 1 is empty"),
        (
            encode(ChooseQuery(request_id="r1", text="x", options=["a"] * 101)),
            "101 options, more than 100",
        ),
    ],
)
def test_bad_choose_queries_are_invalid_requests(
    vlm_server: FakeVlmServer, bus: InMemoryBus, payload: bytes, expected: str
) -> None:
    with pytest.raises(BusError) as info:
        choose(bus, payload)
    assert info.value.error.code is ErrorCode.INVALID_REQUEST
    assert expected in info.value.error.message
    assert vlm_server.requests == []


@pytest.mark.parametrize("call", ["describe", "choose"])
def test_a_cancel_abandons_a_describe_or_choose_in_flight(
    vlm_server: FakeVlmServer, bus: InMemoryBus, call: str
) -> None:
    vlm_server.hold = True

    def ask() -> BusError:
        with pytest.raises(BusError) as info:
            if call == "describe":
                describe(bus, rgb_payload(), encode(DescribeQuery(request_id="r7")))
            else:
                choose(bus, encode(ChooseQuery(request_id="r7", text="x", options=["a"])))
        return info.value

    with ThreadPoolExecutor(max_workers=1) as pool:
        pending = pool.submit(ask)
        assert vlm_server.wait_in_flight(1)
        bus.publish(keys.vlm_cancel("r7"), b"")
        error = pending.result(timeout=5)
    assert error.error.code is ErrorCode.INTERRUPTED
    noun = "description" if call == "describe" else "choice"
    assert error.error.message == f"the {noun} was abandoned: its request was cancelled"
