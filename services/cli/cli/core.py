"""What the command line decides and shows, without I/O: exit statuses, outcomes, progress.

A request ends in one :class:`Outcome`; each outcome has one exit status, so scripts can tell
"arrived" from "failed" from "stopped" from "may still be moving" without parsing text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from shared.messages import ErrorCode, NavProgress, RequestEvent, RequestStage


class ExitStatus(IntEnum):
    """The ``langnav`` command's exit statuses (the README lists them)."""

    SUCCEEDED = 0
    """The request ended ``succeeded`` (or a listing worked)."""
    FAILED = 1
    """The request ended ``failed``; the robot is not moving (its error says why)."""
    USAGE = 2
    """Bad arguments or settings (argparse's own status)."""
    CANCELED = 3
    """The request ended ``canceled``: the robot confirmed it stopped."""
    STOP_UNCONFIRMED = 4
    """A stop was asked but not confirmed: the robot may still be moving."""
    REFUSED = 5
    """The gateway refused (bad key, unknown robot or request, busy, rate limited, invalid)."""
    UNREACHABLE = 6
    """No gateway, a lost connection or no ending in time: the request's outcome is unknown."""


@dataclass(frozen=True)
class Outcome:
    """How a command ended: its exit status and the sentence that says so."""

    status: ExitStatus
    message: str
    request_id: str | None = None

    @property
    def name(self) -> str:
        """The outcome's name in ``--json`` output (``succeeded``, ``stop_unconfirmed``, …)."""
        return self.status.name.lower()


def outcome_of(event: RequestEvent, *, interrupted: bool = False) -> Outcome:
    """Return the outcome a request's terminal ``event`` means (``interrupted``: by us)."""
    rid = event.request_id
    if event.stage is RequestStage.SUCCEEDED:
        suffix = " (it got there before the stop)" if interrupted else ""
        return Outcome(ExitStatus.SUCCEEDED, f"{event.message}{suffix}", rid)
    if event.stage is RequestStage.CANCELED:
        who = "" if interrupted else " (by another client)"
        return Outcome(ExitStatus.CANCELED, f"Stopped{who}: the robot confirmed it.", rid)
    if event.error is not None and event.error.code is ErrorCode.STOP_UNCONFIRMED:
        return Outcome(ExitStatus.STOP_UNCONFIRMED, event.message, rid)
    return Outcome(ExitStatus.FAILED, event.message, rid)


def outcome_of_stage(stage: RequestStage, request_id: str) -> Outcome | None:
    """Return the outcome of a request known only by its stage; None while it goes on."""
    if stage is RequestStage.SUCCEEDED:
        return Outcome(ExitStatus.SUCCEEDED, "It had arrived already.", request_id)
    if stage is RequestStage.CANCELED:
        return Outcome(ExitStatus.CANCELED, "It had been stopped already.", request_id)
    if stage is RequestStage.FAILED:
        return Outcome(ExitStatus.FAILED, "It had failed already.", request_id)
    return None


def unconfirmed(request_id: str | None, why: str) -> Outcome:
    """Return the outcome of a stop we asked for and never saw confirmed."""
    return Outcome(
        ExitStatus.STOP_UNCONFIRMED, f"{why}: the robot may still be moving.", request_id
    )


BAR_WIDTH = 24


@dataclass
class ProgressBar:
    """A navigation's progress as a bar: distance done of the longest distance seen."""

    total_m: float = 0.0
    recoveries: int = 0

    def update(self, progress: NavProgress) -> str:
        """Take one progress report; return the bar line."""
        left = max(0.0, progress.distance_remaining)
        self.total_m = max(self.total_m, left)
        done = 1.0 - left / self.total_m if self.total_m > 0 else 0.0
        filled = round(done * BAR_WIDTH)
        eta = progress.estimated_time_remaining_s
        eta_text = f", ETA {_duration(eta)}" if math.isfinite(eta) and eta > 0 else ""
        bar = "#" * filled + "-" * (BAR_WIDTH - filled)
        return f"[{bar}] {done:4.0%}  {left:.1f} m to go{eta_text}"

    def recovered(self, progress: NavProgress) -> bool:
        """Whether this report counts a recovery the previous ones did not."""
        more = progress.number_of_recoveries > self.recoveries
        self.recoveries = max(self.recoveries, progress.number_of_recoveries)
        return more


def _duration(seconds: float) -> str:
    whole = round(seconds)
    return f"{whole // 60} min {whole % 60:02d} s" if whole >= 60 else f"{whole} s"


STAGE_WIDTH = max(len(s.value) for s in RequestStage)


def labelled(label: str, text: str) -> str:
    """Return a line of the human output: a label in the stages' column, then ``text``."""
    return f"{label:<{STAGE_WIDTH}}  {text}"


def event_line(event: RequestEvent) -> str:
    """Return one event as a line: its stage, then its message."""
    return labelled(event.stage.value, event.message)
