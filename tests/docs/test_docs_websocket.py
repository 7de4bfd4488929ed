"""docs/websocket.md documents every chat frame with exactly the fields the gateway uses."""

from __future__ import annotations

import re
import typing
from pathlib import Path

import pytest
from pydantic import BaseModel

from gateway.core import frames as core_frames
from shared.messages import RequestEvent

DOC = (Path(__file__).resolve().parents[2] / "docs" / "websocket.md").read_text()


def section(title: str) -> str:
    """Return the text of the ``## title`` section."""
    return DOC.split(f"\n## {title}\n", 1)[1].split("\n## ", 1)[0]


def documented(part: str) -> dict[str, set[str]]:
    """Return each ``### `name``` of a section with the field names of its table."""
    frames = {}
    for block in re.split(r"\n### ", "\n" + part)[1:]:
        name = re.match(r"`(\w+)`", block)
        assert name, block[:40]
        frames[name.group(1)] = set(re.findall(r"^\| `(\w+)` \|", block, re.M))
    return frames


def server_frames() -> dict[str, set[str]]:
    """Return every server frame model of the gateway: its type and its other fields."""
    frames = {}
    for model in vars(core_frames).values():
        if (
            isinstance(model, type)
            and issubclass(model, BaseModel)
            and "type" in model.model_fields
        ):
            [kind] = typing.get_args(model.model_fields["type"].annotation)
            frames[kind] = set(model.model_fields) - {"type"}
    return frames


def test_every_server_frame_is_documented_with_its_fields() -> None:
    assert documented(section("Server frames")) == server_frames()


def test_every_client_frame_is_documented_with_its_fields() -> None:
    # The fields parse_client_frame accepts for each type (the frames' one definition).
    accepted = {kind: set(fields) - {"type"} for kind, fields in core_frames._FIELDS.items()}
    assert documented(section("Client frames")) == accepted


@pytest.mark.parametrize("model", [RequestEvent])
def test_the_event_table_lists_every_field(model: type[BaseModel]) -> None:
    rows = set(re.findall(r"^\| `(\w+)` \|", section(f"`{model.__name__}`"), re.M))
    assert rows == set(model.model_fields)
