"""How the navigator reads the answers to its queries and says what went wrong."""

from __future__ import annotations

from pydantic import ValidationError

from shared.bus import ZENOH_TIMEOUT_REPLY, Reply
from shared.errors import first_error

EARLY_END_S = 0.5
"""A query that ended this much before its timeout without a reply was not waited out."""


def reason(exc: ValueError) -> str:
    """Say what is wrong with a command: pydantic's first error as ``loc: msg``."""
    if isinstance(exc, ValidationError):
        return first_error(exc)
    return str(exc)


def first_ok(replies: list[Reply]) -> Reply | None:
    """Return the first reply that is not an error."""
    return next((r for r in replies if r.ok), None)


def why_no_answer(
    replies: list[Reply], what: str, timeout_s: float, elapsed_s: float | None = None
) -> str:
    """Say why a query to the robot's side got no usable reply."""
    if not replies and elapsed_s is not None and elapsed_s < timeout_s - EARLY_END_S:
        # Zenoh ends a query early when no queryable matches or the one asked went away.
        return (
            f"nothing answered the {what} (after {elapsed_s:.1f} s): the robot's side is "
            "unreachable (the bridge restarting, or the robot gone)"
        )
    text = replies[0].payload.decode(errors="replace")[:200] if replies else ""
    if not replies or text == ZENOH_TIMEOUT_REPLY:  # Zenoh's own error once the time is up
        return f"Nav2 did not answer the {what} within {timeout_s:g} s"
    return f"the bridge failed the {what}: {text}"
