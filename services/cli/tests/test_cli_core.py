"""The command line's outcomes, exit statuses and progress bar, without a gateway."""

from __future__ import annotations

import pytest

from cli.core import ExitStatus, ProgressBar, outcome_of, unconfirmed
from cli.main import parser
from shared.messages import ErrorCode, ErrorInfo, NavProgress, Pose2D, RequestEvent, RequestStage


def _end(stage: RequestStage, message: str, code: ErrorCode | None = None) -> RequestEvent:
    error = ErrorInfo(code=code, message=message) if code is not None else None
    return RequestEvent(
        request_id="r1", robot="bot1", seq=9, stage=stage, message=message, error=error
    )


@pytest.mark.parametrize(
    ("event", "interrupted", "status"),
    [
        (_end(RequestStage.SUCCEEDED, "Arrived"), False, ExitStatus.SUCCEEDED),
        (_end(RequestStage.SUCCEEDED, "Arrived"), True, ExitStatus.SUCCEEDED),
        (_end(RequestStage.CANCELED, "Canceled"), True, ExitStatus.CANCELED),
        (_end(RequestStage.FAILED, "no", ErrorCode.TARGET_NOT_FOUND), False, ExitStatus.FAILED),
        (
            _end(RequestStage.FAILED, "may move", ErrorCode.STOP_UNCONFIRMED),
            True,
            ExitStatus.STOP_UNCONFIRMED,
        ),
    ],
)
def test_each_ending_has_its_exit_status(
    event: RequestEvent, interrupted: bool, status: ExitStatus
) -> None:
    outcome = outcome_of(event, interrupted=interrupted)
    assert (outcome.status, outcome.request_id) == (status, "r1")


def test_a_stop_is_confirmed_only_by_the_canceled_ending() -> None:
    assert "confirmed" in outcome_of(_end(RequestStage.CANCELED, "x"), interrupted=True).message
    assert "another client" in outcome_of(_end(RequestStage.CANCELED, "x")).message
    late = outcome_of(_end(RequestStage.SUCCEEDED, "Arrived"), interrupted=True)
    assert "before the stop" in late.message
    maybe = unconfirmed("r1", "no confirmation within 30 s")
    assert maybe.status is ExitStatus.STOP_UNCONFIRMED and "may still be moving" in maybe.message


def _progress(left: float, eta: float, recoveries: int = 0) -> NavProgress:
    return NavProgress(
        request_id="r1",
        current_pose=Pose2D(x=0.0, y=0.0),
        distance_remaining=left,
        navigation_time_s=1.0,
        estimated_time_remaining_s=eta,
        number_of_recoveries=recoveries,
    )


def test_the_bar_fills_against_the_longest_distance_seen_and_shows_the_eta() -> None:
    bar = ProgressBar()
    assert bar.update(_progress(4.0, 16.0)).endswith("  0%  4.0 m to go, ETA 16 s")
    line = bar.update(_progress(1.0, 75.0))
    assert line.startswith("[" + "#" * 18 + "-" * 6 + "]")
    assert line.endswith(" 75%  1.0 m to go, ETA 1 min 15 s")
    assert bar.update(_progress(0.0, 0.0)).endswith("100%  0.0 m to go")


def test_a_recovery_is_reported_once() -> None:
    bar = ProgressBar()
    assert not bar.recovered(_progress(2.0, 5.0))
    assert bar.recovered(_progress(2.0, 5.0, recoveries=1))
    assert not bar.recovered(_progress(2.0, 5.0, recoveries=1))


def test_every_command_parses_and_says_need_a_robot() -> None:
    args = parser().parse_args(["say", "go to the chair", "--robot", "bot1", "--json"])
    assert (args.text, args.robot, args.json, args.stop_wait) == (
        "go to the chair",
        "bot1",
        True,
        30.0,
    )
    with pytest.raises(SystemExit) as exited:
        parser().parse_args(["history"])
    assert exited.value.code == ExitStatus.USAGE
