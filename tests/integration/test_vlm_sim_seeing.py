"""The simulated VLM sees what a real one would: only the frame, only what is large enough,
no depth; it tells alike instances apart by what the image shows, says when an attribute asked
for is not there, describes the scene and chooses among listed objects.

Frames are rendered from the shipped ``two_chairs`` world (a red chair on the left, a green one
on the right, a blue mailbox beside it, a sofa behind the robot); the questions are asked and
read by the vlm proxy's own prompts and parsing (``vlm.core``), so both sides of the protocol
are the real ones.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from shared.messages import LocateResult, Pose2D
from sim_robot.adapters.simulator import vlm_settings_for
from sim_robot.core.camera import camera_pose
from sim_robot.core.colours import colour_name
from sim_robot.core.embedder import get_embedder
from sim_robot.core.ground_truth import FrameHistory, GroundTruthFrame
from sim_robot.core.render import Renderer
from sim_robot.core.world import load_world
from sim_robot.vlm_server import TargetChooser, VlmServerSettings, create_app
from vlm.config import VlmSettings
from vlm.core import (
    CallConfig,
    PreparedCall,
    finish_call,
    finish_choose,
    finish_describe,
    prepare_call,
    prepare_choose,
    prepare_describe,
)

WORLD = load_world("two_chairs")


def _render(x: float, y: float, yaw: float) -> tuple[np.ndarray, GroundTruthFrame]:
    frame = Renderer(WORLD).render(camera_pose(Pose2D(x=x, y=y, yaw=yaw), WORLD.camera.mount))
    return np.ascontiguousarray(frame.rgb), frame.ground_truth(1.0)


START = _render(WORLD.robot.start.x, WORLD.robot.start.y, WORLD.robot.start.yaw)


SETTINGS = vlm_settings_for(WORLD, VlmServerSettings())
CHOOSER = TargetChooser(get_embedder, SETTINGS)
"""One chooser for every app: its label embeddings are computed once."""


def _client(frame: GroundTruthFrame, **settings: Any) -> TestClient:
    history = FrameHistory()
    history.add(frame)
    server = SETTINGS.model_copy(update=settings)
    return TestClient(create_app(lambda: [history], server, CHOOSER))


@pytest.fixture(scope="module")
def ask() -> Callable[[str], LocateResult]:
    client = _client(START[1])
    config = VlmSettings().call_config()

    def locate(text: str) -> LocateResult:
        call = prepare_call(config, START[0], text)
        return finish_call(config, call, _post(client, call), 0.0)

    return locate


def _post(client: TestClient, call: PreparedCall, path: str = "/v1/chat/completions") -> Any:
    response = client.post(path, content=call.body, headers={"Content-Type": "application/json"})
    assert response.status_code == 200, response.text
    return response.json()


def test_alike_instances_come_left_to_right_described_by_their_colour(
    ask: Callable[[str], LocateResult],
) -> None:
    result = ask("Take me to the chair")
    assert result.found and result.target == "chair"
    assert [d.description for d in result.detections] == ["red chair", "green chair"]
    left, right = result.detections
    assert left.bbox.center[0] < 320 < right.bbox.center[0]
    assert result.selected is None and result.unmet is None  # the words pick neither
    assert "red chair on the left" in result.reply and "green chair on the right" in result.reply


@pytest.mark.parametrize(
    ("text", "selected"),
    [
        ("Go to the chair on the left", 0),
        ("the right chair please", 1),
        ("Take me to the red chair", 0),
        ("I want to sit on the green chair", 1),
        ("Go to the chair next to the mailbox", 1),
        ("Go to the chair next to the blue mailbox", 1),
        ("the big chair", 0),  # the red one is nearer, so it looks bigger
        ("the small chair", 1),
        ("Go to the nearest chair", None),  # depth is not in the image
        ("Go to the farthest chair", None),
    ],
)
def test_the_words_pick_an_instance_by_what_the_image_shows(
    ask: Callable[[str], LocateResult], text: str, selected: int | None
) -> None:
    result = ask(text)
    assert result.target == "chair" and len(result.detections) == 2
    assert result.selected == selected, result.reply
    if selected is not None:
        picked = result.detections[selected].description
        assert picked is not None and picked in result.reply


def test_an_attribute_no_instance_has_is_said_and_picks_none(
    ask: Callable[[str], LocateResult],
) -> None:
    mailbox = ask("Go to the red mailbox")
    assert mailbox.found and mailbox.selected is None
    assert mailbox.unmet == "the mailbox I can see is blue, not red"
    assert mailbox.reply == "The mailbox I can see is blue, not red."
    chairs = ask("the blue chair")
    assert chairs.found and len(chairs.detections) == 2 and chairs.selected is None
    assert chairs.unmet == "the chairs I can see are red and green, not blue"
    assert ask("Go to the blue mailbox").selected == 0 and ask("the mailbox").unmet is None


def test_only_what_the_frame_shows_is_seen() -> None:
    # The sofa is behind the robot: not in view, whatever the world holds.
    assert not _locate(START, "Take me to the sofa").found
    turned = _render(0.0, 0.0, np.pi)
    sofa = _locate(turned, "Take me to the sofa")
    assert sofa.found and sofa.detections[0].description == "teal sofa"


def test_an_object_too_small_in_the_image_is_not_seen() -> None:
    rgb, frame = START
    [mailbox] = [o for o in frame.visible if o.label == "mailbox"]
    tiny = dataclasses.replace(mailbox, pixel_count=100)
    small = dataclasses.replace(frame, visible=(*[o for o in frame.visible if o != mailbox], tiny))
    assert not _locate((rgb, small), "Reach the mailbox").found
    assert _locate((rgb, small), "Reach the mailbox", min_visible_pixels=50).found
    thin = dataclasses.replace(
        mailbox, bbox=mailbox.bbox.model_copy(update={"x_max": mailbox.bbox.x_min + 4})
    )
    narrow = dataclasses.replace(frame, visible=(*[o for o in frame.visible if o != mailbox], thin))
    assert not _locate((rgb, narrow), "Reach the mailbox").found


def test_the_answer_does_not_depend_on_depth() -> None:
    rgb, frame = START
    swapped = dataclasses.replace(
        frame,
        visible=tuple(
            dataclasses.replace(o, distance_m=10.0 - o.distance_m) for o in frame.visible
        ),
    )
    for text in ("Take me to the chair", "the chair on the right", "the big chair"):
        assert _locate((rgb, swapped), text) == _locate(START, text)


def _locate(
    rendered: tuple[np.ndarray, GroundTruthFrame], text: str, **settings: Any
) -> LocateResult:
    config = VlmSettings().call_config()
    call = prepare_call(config, rendered[0], text)
    return finish_call(config, call, _post(_client(rendered[1], **settings), call), 0.0)


@pytest.mark.parametrize("backend", ["openai", "ollama"])
def test_the_scene_is_described_object_by_object(backend: str) -> None:
    config: CallConfig = VlmSettings(backend=backend).call_config()
    call = prepare_describe(config, START[0])
    path = "/api/chat" if backend == "ollama" else "/v1/chat/completions"
    scene = finish_describe(config, call, _post(_client(START[1]), call, path), 0.0)
    assert [(o.label, o.description) for o in scene.objects] == [
        ("chair", "red chair"),
        ("chair", "green chair"),
        ("mailbox", "blue mailbox"),
    ]
    assert scene.reply == (
        "I can see a red chair on the left side of the image, a green chair on the right side "
        "of the image and a blue mailbox on the right side of the image."
    )


@pytest.mark.parametrize("backend", ["openai", "ollama"])
@pytest.mark.parametrize(
    ("text", "index"),
    [
        ("I want to watch TV", 1),
        ("take me to the sofa", 1),
        ("I need to send a letter", 2),
        ("Tell me a joke", None),
    ],
)
def test_a_choice_among_remembered_objects_is_text_only(
    backend: str, text: str, index: int | None
) -> None:
    config = VlmSettings(backend=backend).call_config()
    options = ["red chair", "teal sofa with a tv in front", "blue mailbox"]
    path = "/api/chat" if backend == "ollama" else "/v1/chat/completions"
    data = _post(_client(START[1]), prepare_choose(config, text, options), path)
    result = finish_choose(config, data, options, 0.0)
    assert result.index == index, result.reply
    if index is not None:
        assert options[index] in result.reply


@pytest.mark.parametrize(
    ("rgb", "name"),
    [
        ((185, 40, 35), "red"),
        ((120, 25, 20), "red"),
        ((40, 150, 60), "green"),
        ((30, 70, 185), "blue"),
        ((105, 70, 45), "brown"),
        ((55, 115, 125), "teal"),
        ((225, 180, 150), "beige"),
        ((90, 90, 95), "grey"),
        ((240, 240, 236), "white"),
        ((20, 20, 24), "black"),
        ((230, 200, 40), "yellow"),
        ((230, 120, 30), "orange"),
    ],
)
def test_colours_are_named_as_people_name_them(rgb: tuple[int, int, int], name: str) -> None:
    assert colour_name(rgb) == name
