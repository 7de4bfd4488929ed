"""The system as the gateway sees it: live services (liveliness tokens) and each robot's frames."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

from pydantic import BaseModel, Field

from shared.messages import RobotStatus

HEALTH_SERVICES: tuple[str, ...] = ("coordinator", "vlm", "grounding", "navigator")
"""The services a request needs, each followed by its liveliness tokens."""


class ServiceHealth(BaseModel):
    """One service as its liveliness tokens show it."""

    alive: bool
    instances: int = Field(ge=0, description="Live liveliness tokens of the service.")


class RobotHealth(BaseModel):
    """One robot as its coordinator reports it."""

    frames_ok: bool = Field(description="The coordinator holds a recent RGB-D frame.")
    active_request: str | None = None


class Health(BaseModel):
    """The system as the gateway sees it: ``ok`` only when a request could be served now."""

    status: Literal["ok", "degraded"]
    coordinators: int = Field(ge=0, description="Live coordinator liveliness tokens.")
    services: dict[str, ServiceHealth]
    robots: dict[str, RobotHealth]
    problems: list[str] = Field(description="What keeps the status from ok, one per line.")


def assess_health(tokens: Sequence[str], statuses: Sequence[RobotStatus]) -> Health:
    """Judge the system from live liveliness token keys and the robots' statuses."""
    counts = dict.fromkeys(HEALTH_SERVICES, 0)
    for key in set(tokens):
        service = key.split("/")[-2] if key.count("/") >= 2 else ""
        if service in counts:
            counts[service] += 1
    services = {name: ServiceHealth(alive=n > 0, instances=n) for name, n in counts.items()}
    robots = {
        s.robot: RobotHealth(frames_ok=s.frames_ok, active_request=s.active_request)
        for s in sorted(statuses, key=lambda s: s.robot)
    }
    problems = [f"no {name} service is alive" for name, n in counts.items() if not n]
    if counts["coordinator"] and not robots:
        problems.append("no robot status answered")
    problems += [f"{n} has no camera frames yet" for n, r in robots.items() if not r.frames_ok]
    return Health(
        status="degraded" if problems else "ok",
        coordinators=counts["coordinator"],
        services=services,
        robots=robots,
        problems=problems,
    )
