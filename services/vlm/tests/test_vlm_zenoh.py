"""``python -m vlm`` with a real Zenoh router and a local HTTP VLM server: answer, stop."""

from __future__ import annotations

import json
import signal
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np
import pytest

from shared import keys
from shared.bus import query_model
from shared.messages import ErrorCode, LocateQuery, LocateResult, ServiceError, decode, encode
from shared.ros.codec import RosCodec
from shared.ros.images import rgb_image
from shared.zenoh_bus import ZenohBus
from tooling.fake_vlm import FakeVlmServer

if TYPE_CHECKING:
    from conftest import ServiceRunner

CODEC = RosCodec()


def test_service_process_answers_and_stops_cleanly(
    zenoh_bus: ZenohBus, zenoh_service: ServiceRunner, vlm_server: FakeVlmServer
) -> None:
    vlm_server.content = json.dumps(
        {
            "target": "chair",
            "found": True,
            "reply": "You can sit on the chair.",
            "objects": [{"bbox_2d": [161, 119, 322, 238], "label": "chair"}],
        }
    )
    env = {"LANGNAV_VLM_BASE_URL": vlm_server.base_url, "LANGNAV_VLM_API_KEY": "sk-itest"}
    with zenoh_service("vlm", env) as proc:
        image = rgb_image(
            CODEC,
            np.full((480, 640, 3), 90, np.uint8),
            {"sec": 1, "nanosec": 0},
            "camera_color_optical_frame",
        )
        result = query_model(
            zenoh_bus,
            keys.vlm_locate(),
            LocateResult,
            CODEC.encode(image),
            attachment=encode(LocateQuery(request_id="r1", text="I want to sit")),
            timeout=10.0,
            service="vlm",
        )
        assert result.found and result.reply == "You can sit on the chair."
        # 161 * 640 / 644 = 160, 119 * 480 / 476 = 120
        box = result.detections[0].bbox
        assert (box.x_min, box.y_min) == pytest.approx((160.0, 120.0))
        headers = {k.lower(): v for k, v in vlm_server.headers[0].items()}
        assert headers["authorization"] == "Bearer sk-itest"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0


def test_a_cancel_published_over_zenoh_abandons_the_locate(
    zenoh_bus: ZenohBus, zenoh_service: ServiceRunner, vlm_server: FakeVlmServer
) -> None:
    vlm_server.hold = True
    with zenoh_service("vlm", {"LANGNAV_VLM_BASE_URL": vlm_server.base_url}) as proc:
        image = rgb_image(CODEC, np.zeros((48, 64, 3), np.uint8), {"sec": 1, "nanosec": 0}, "cam")
        with ThreadPoolExecutor(max_workers=1) as pool:
            pending = pool.submit(
                zenoh_bus.query,
                keys.vlm_locate(),
                CODEC.encode(image),
                attachment=encode(LocateQuery(request_id="r7", text="Reach the door")),
                timeout=20.0,
            )
            assert vlm_server.wait_in_flight(1, timeout=10)
            zenoh_bus.publish(keys.vlm_cancel("r7"), b"", reliable=True)
            [reply] = pending.result(timeout=10)
        assert not reply.ok
        assert decode(ServiceError, reply.payload).error.code is ErrorCode.INTERRUPTED
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
