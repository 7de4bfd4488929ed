"""Settings shared by every service: the Zenoh connection, logging, and robot descriptions."""

from __future__ import annotations

import logging
import os
import re
import socket
from enum import StrEnum
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict, SettingsError

from shared.errors import all_errors

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"

S = TypeVar("S", bound=BaseSettings)


def load_settings(settings: type[S], program: str) -> S:
    """Read ``settings`` from the environment, or stop (status 1) with one line naming each
    bad setting: a service started wrong says why, without a traceback."""
    try:
        return settings()
    except ValidationError as exc:
        prefix = settings.model_config.get("env_prefix") or ""
        raise SystemExit(
            f"{program}: invalid settings ({prefix}*): {all_errors(exc, 'settings')}"
        ) from None
    except SettingsError as exc:  # a value that should be JSON (a list, a mapping) is not
        raise SystemExit(f"{program}: invalid settings: {exc}") from None


class ZenohSettings(BaseSettings):
    """How a service joins the Zenoh network (``LANGNAV_ZENOH_…``)."""

    model_config = SettingsConfigDict(env_prefix="LANGNAV_ZENOH_", extra="forbid")

    connect: list[str] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    """Router endpoints to connect to."""
    mode: str = "client"
    """Zenoh mode of the service's session ("client" or "peer")."""
    listen: list[str] = Field(default_factory=list)
    """Endpoints to listen on (used by the router, or a peer)."""
    user: str | None = None
    """Identity to authenticate as (Zenoh's ``transport/auth/usrpwd``); the router's access
    control grants each identity its keys (``tooling.access``). Unset: no authentication, which
    a router with access control refuses."""
    password_file: Path | None = None
    """File whose first line is ``user``'s password (made by ``python -m tooling.access``)."""

    @model_validator(mode="after")
    def _user_and_password_together(self) -> ZenohSettings:
        if (self.user is None) != (self.password_file is None):
            raise ValueError("set both user and password_file, or neither")
        return self

    def password(self) -> str | None:
        """Return the password ``password_file`` holds (None without one)."""
        return read_password(self.password_file) if self.password_file is not None else None


def read_password(path: Path) -> str:
    """Return the password a password file holds (its first line); ValueError if none."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise ValueError(f"cannot read the Zenoh password file: {exc}") from exc
    password = lines[0].strip() if lines else ""
    if not password:
        raise ValueError(f"the Zenoh password file {path} is empty")
    return password


class RosDistro(StrEnum):
    """ROS 2 distributions whose NavigateToPose definition we speak."""

    HUMBLE = "humble"
    JAZZY = "jazzy"


class RobotTopics(BaseModel):
    """ROS names a robot exposes through the bridge (all configurable per robot)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    color_image: str = "/camera/color/image_raw"
    camera_info: str = "/camera/color/camera_info"
    depth_image: str = "/camera/aligned_depth_to_color/image_raw"
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    map: str = "/map"
    plan: str = "/plan"
    """Nav2's global path (``nav_msgs/Path``, planner_server's ``plan``), for the chat page."""
    navigate_to_pose: str = "/navigate_to_pose"
    spin: str = "/spin"
    """Nav2's Spin behaviour action (the behavior server's)."""


class RobotConfig(BaseModel):
    """One robot: its langnav id, bridge namespace, topic names, frames and ROS distro."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")
    namespace: str | None = None
    """Bridge namespace; the robot's name when unset."""
    topics: RobotTopics = Field(default_factory=RobotTopics)
    map_frame: str = "map"
    base_frame: str = "base_link"
    ros_distro: RosDistro = RosDistro.JAZZY
    color_compressed: bool = False
    """Take colour from image_transport's ``<color_image>/compressed`` (sensor_msgs/
    CompressedImage, JPEG or PNG) instead of the raw topic: a tenth of the bandwidth over the
    robot's link, and the VLM gets the robot's own JPEG."""

    @property
    def bridge_namespace(self) -> str:
        """The namespace its bridge keys start with."""
        return self.namespace if self.namespace is not None else self.name

    @property
    def color_topic(self) -> str:
        """The colour topic langnav reads: the raw one, or its ``/compressed`` sibling."""
        raw = self.topics.color_image
        return f"{raw.rstrip('/')}/compressed" if self.color_compressed else raw


def default_robots() -> list[RobotConfig]:
    """Return the robot set of the embedded demo (one robot, ``bot1``)."""
    return [RobotConfig(name="bot1")]


def default_instance() -> str:
    """Return a liveliness instance name unique to this process (host and pid)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "-", f"{socket.gethostname()}-{os.getpid()}")


_UNPRINTABLE = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029\ud800-\udfff]")


def escape_control(text: str) -> str:
    """Return ``text`` with control characters, line separators and lone surrogates escaped.

    Log lines carry users' words: a newline in them must not forge a line of its own, nor an
    ESC sequence repaint an operator's terminal.
    """
    return _UNPRINTABLE.sub(lambda m: ascii(m.group())[1:-1], text)


class EscapingFormatter(logging.Formatter):
    """Formats a record with its message escaped (tracebacks keep their own lines)."""

    def formatMessage(self, record: logging.LogRecord) -> str:  # noqa: N802 - logging's name
        record.message = escape_control(record.message)
        return super().formatMessage(record)


def configure_logging(level: str) -> None:
    """Set up structured-enough logging for a service process, user text escaped."""
    handler = logging.StreamHandler()
    handler.setFormatter(EscapingFormatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logging.basicConfig(level=level.upper(), handlers=[handler])
