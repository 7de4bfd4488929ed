"""The vlm proxy's real client against the simulator's VLM server under uvicorn, per convention.

Both sides pick the convention from the model name (the proxy guesses it, the server is served
as its convention's model), except ``pixels``, which the proxy is told. Each backend that the
simulator speaks (OpenAI-compatible, vLLM's and llama.cpp's structured-output fields, Ollama's
native ``/api/chat``) is exercised over a real loopback socket.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from shared.boxes import BoxConvention
from shared.messages import BBox, ErrorCode, LocateResult
from sim_robot.adapters.http_server import UvicornThread
from sim_robot.core.embedder import get_embedder
from sim_robot.core.ground_truth import FrameHistory, GroundTruthFrame, VisibleObject, thumbnail
from sim_robot.vlm_server import TargetChooser, VlmServerSettings, create_app
from vlm.adapters.vlm_client import VlmClient
from vlm.config import VlmSettings
from vlm.errors import VlmError

WIDTH, HEIGHT = 640, 480
PERSON = BBox(x_min=101, y_min=150, x_max=181, y_max=421)
MAILBOX = BBox(x_min=420, y_min=253, x_max=503, y_max=400)
CHAIRS = (
    BBox(x_min=50, y_min=200, x_max=150, y_max=400),
    BBox(x_min=400, y_min=220, x_max=480, y_max=380),
)


def _scene() -> np.ndarray:
    img = np.full((HEIGHT, WIDTH, 3), (180, 190, 200), np.uint8)
    img[300:] = (110, 95, 80)
    for box, colour in ((PERSON, (225, 170, 140)), (MAILBOX, (30, 60, 200))):
        img[int(box.y_min) : int(box.y_max), int(box.x_min) : int(box.x_max)] = colour
    return img


def _chairs() -> np.ndarray:
    img = np.full((HEIGHT, WIDTH, 3), 60, np.uint8)
    for box in CHAIRS:
        img[int(box.y_min) : int(box.y_max), int(box.x_min) : int(box.x_max)] = 240
    return img


SCENE, TWO_CHAIRS = _scene(), _chairs()


@pytest.fixture(scope="module")
def history() -> FrameHistory:
    history = FrameHistory()
    history.add(
        GroundTruthFrame(
            1.0,
            WIDTH,
            HEIGHT,
            thumbnail(SCENE),
            (
                VisibleObject("person", 1, PERSON, 80 * 271, 4.4),
                VisibleObject("mailbox", 2, MAILBOX, 83 * 147, 4.9),
            ),
        )
    )
    history.add(
        GroundTruthFrame(
            2.0,
            WIDTH,
            HEIGHT,
            thumbnail(TWO_CHAIRS),
            (
                VisibleObject("chair", 3, CHAIRS[1], 80 * 160, 5.0),
                VisibleObject("chair", 4, CHAIRS[0], 100 * 200, 3.0),
            ),
        )
    )
    return history


@pytest.fixture(scope="module")
def chooser() -> TargetChooser:
    return TargetChooser(get_embedder, VlmServerSettings())


class SimServer:
    """A simulated VLM server on a free loopback port."""

    def __init__(self, history: FrameHistory, chooser: TargetChooser, **settings: Any) -> None:
        self.settings = VlmServerSettings(**settings)
        app = create_app(lambda: [history], self.settings, chooser)
        self._thread = UvicornThread(app, "127.0.0.1", 0)
        self._thread.start()
        self.root = f"http://127.0.0.1:{self._thread.port}"

    def stop(self) -> None:
        self._thread.stop()


@pytest.fixture(scope="module", params=list(BoxConvention), ids=[c.value for c in BoxConvention])
def server(
    request: pytest.FixtureRequest, history: FrameHistory, chooser: TargetChooser
) -> Iterator[SimServer]:
    sim = SimServer(history, chooser, convention=request.param)
    yield sim
    sim.stop()


def _proxy_settings(server: SimServer, **overrides: Any) -> VlmSettings:
    convention = server.settings.convention
    values: dict[str, Any] = {
        "base_url": f"{server.root}/v1",
        "model": server.settings.served_model,
        "timeout_s": 20.0,
        "retry_backoff_s": 0.01,
    }
    if convention is BoxConvention.PIXELS:
        values["convention"] = "pixels"  # no model name says "pixels"
    values.update(overrides)
    if values.get("backend") == "ollama":
        values["base_url"] = server.root
    return VlmSettings(**values)


def _boxes(result: LocateResult) -> list[tuple[float, float, float, float]]:
    return [(d.bbox.x_min, d.bbox.y_min, d.bbox.x_max, d.bbox.y_max) for d in result.detections]


def _edges(box: BBox) -> tuple[float, float, float, float]:
    return (box.x_min, box.y_min, box.x_max, box.y_max)


@pytest.mark.parametrize("backend", ["openai", "vllm", "llamacpp", "lmstudio", "ollama"])
def test_proxy_reads_every_convention_from_every_backend(server: SimServer, backend: str) -> None:
    settings = _proxy_settings(server, backend=backend)
    assert settings.effective_convention is server.settings.convention
    with VlmClient(settings) as client:
        result = client.locate(SCENE, "I need to send a letter. Can you give me a way to send it?")
    assert result.found and result.target == "mailbox"
    assert result.reply == "You can send the letter by placing it in the mailbox."
    assert result.model == server.settings.served_model
    (box,) = _boxes(result)
    # Integer conventions round to their grid: 1000 steps (0.64 px) or 28-px-ish Qwen pixels.
    assert box == pytest.approx(_edges(MAILBOX), abs=1.0)


def test_several_instances_come_back_left_to_right_with_the_one_the_words_pick(
    server: SimServer,
) -> None:
    with VlmClient(_proxy_settings(server)) as client:
        result = client.locate(TWO_CHAIRS, "I want to sit")
        right = client.locate(TWO_CHAIRS, "Take me to the chair on the right")
    assert result.target == "chair" and len(result.detections) == 2
    for got, expected in zip(_boxes(result), CHAIRS, strict=True):
        assert got == pytest.approx(_edges(expected), abs=1.0)
    assert result.reply.startswith("You can sit on the chair. Two chairs are in view")
    assert result.selected is None and result.unmet is None  # nothing in the words picks one
    assert right.selected == 1 and right.detections[1].bbox.x_min > 300


def test_absent_target_is_not_visible(server: SimServer) -> None:
    with VlmClient(_proxy_settings(server, backend="ollama")) as client:
        result = client.locate(SCENE, "Go to the microwave")
    assert result.found is False and result.detections == []
    assert result.target == "microwave"
    assert result.reply == "I cannot see a microwave: it is not visible from here."


def test_a_proxy_expecting_another_model_is_told_so(
    history: FrameHistory, chooser: TargetChooser
) -> None:
    sim = SimServer(history, chooser, convention="gemini")
    try:
        settings = VlmSettings(base_url=f"{sim.root}/v1", retry_backoff_s=0.01)
        with VlmClient(settings) as client:
            with pytest.raises(VlmError) as info:
                client.locate(SCENE, "Reach the person")
    finally:
        sim.stop()
    assert info.value.code is ErrorCode.VLM_UNAVAILABLE
    assert info.value.message == (
        "VLM server answered HTTP 404: the model `qwen2.5-vl-7b-instruct` does not exist"
    )


def test_jitter_and_misses_reach_the_proxy(history: FrameHistory, chooser: TargetChooser) -> None:
    sim = SimServer(history, chooser, box_jitter_px=3.0, miss_rate=0.3, seed=11)
    try:
        with VlmClient(_proxy_settings(sim)) as client:
            results = [client.locate(SCENE, "Reach the person") for _ in range(12)]
    finally:
        sim.stop()
    found = [r for r in results if r.found]
    assert 0 < len(found) < len(results)
    assert all(
        r.reply == "I cannot see a person: it is not visible from here."
        for r in results
        if not r.found
    )
    errors = np.array([_boxes(r)[0] for r in found]) - np.array(_edges(PERSON))
    assert 0.5 < errors.std() < 8.0
