"""Scoring, summaries and reports of the evaluation harness (no system running)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

from evaluator.adapters.gateway import _FollowUps
from evaluator.cases import CaseFileError, load_cases
from evaluator.core import ideal_goal, score, summarise
from evaluator.report import markdown, plot, report_json
from shared.messages import (
    BBox,
    Detection,
    GoalEstimate,
    GroundingMethod,
    NavGoal,
    NavOutcome,
    NavProgress,
    NavResult,
    Point3,
    Pose2D,
    RequestEvent,
    RequestStage,
)
from sim_robot.core.world import load_world

CASES = Path(__file__).resolve().parents[1] / "cases"


def _events(*, final: tuple[float, float] | None, stage: RequestStage) -> list[RequestEvent]:
    def ev(seq: int, s: RequestStage, **kw) -> RequestEvent:
        return RequestEvent(
            request_id="r", robot="bot1", seq=seq, stage=s, message=s.value, stamp=seq, **kw
        )

    goal = GoalEstimate(
        target=Point3(x=5.0, y=-1.0, z=0.6),
        goal=NavGoal(position=Point3(x=4.5, y=-1.0)),
        depth_m=5.0,
        pixel=(300.0, 250.0),
        standoff_m=0.3,
        method=GroundingMethod.PAPER,
    )
    progress = NavProgress(
        request_id="r",
        current_pose=Pose2D(x=2.0, y=-0.5),
        distance_remaining=2.5,
        navigation_time_s=8.0,
        estimated_time_remaining_s=9.0,
        number_of_recoveries=0,
    )
    events = [
        ev(0, RequestStage.ACCEPTED),
        ev(
            1,
            RequestStage.GROUNDING,
            reply="I have located the mailbox.",
            detection=Detection(label="mailbox", bbox=BBox(x_min=1, y_min=1, x_max=9, y_max=9)),
        ),
        ev(2, RequestStage.NAVIGATING, goal=goal),
        ev(3, RequestStage.NAVIGATING, progress=progress),
    ]
    result = None
    if final is not None:
        result = NavResult(
            request_id="r",
            outcome=NavOutcome.SUCCEEDED,
            final_pose=Pose2D(x=final[0], y=final[1]),
        )
    events.append(ev(4, stage, result=result))
    return events


def test_shipped_cases_files_load() -> None:
    for path in CASES.glob("*.yaml"):
        cases = load_cases(path)
        assert cases.cases


def test_bad_cases_file_names_the_field(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\ncases:\n  - id: a\n    prompt: hi\n    target: t\n")
    with pytest.raises(CaseFileError, match="cases.0.start"):
        load_cases(path)
    path.write_text("name: [unclosed\n")
    with pytest.raises(CaseFileError, match="cannot read"):
        load_cases(path)


def test_navigating_case_is_scored_like_the_paper() -> None:
    case = load_cases(CASES / "exp2.yaml").cases[3]  # "Reach the mailbox" from (0.07, -0.05)
    result = score(case, _events(final=(4.5, -0.9), stage=RequestStage.SUCCEEDED), elapsed_s=24)
    assert result.succeeded and result.target_named
    # e_nav: final pose (4.5, -0.9) to the mailbox (5, -1).
    assert result.error_m == pytest.approx(((0.5**2) + (0.1**2)) ** 0.5)
    # Trajectory: start -> progress pose -> final pose.
    expected = ((2.0 - 0.07) ** 2 + 0.45**2) ** 0.5 + (2.5**2 + 0.4**2) ** 0.5
    assert result.distance_m == pytest.approx(expected)
    ideal = ideal_goal(case)
    assert ((ideal.x - 5.0) ** 2 + (ideal.y + 1.0) ** 2) ** 0.5 == pytest.approx(0.525)
    off = ((4.5 - ideal.x) ** 2 + (1.0 + ideal.y) ** 2) ** 0.5
    assert result.goal_error_m == pytest.approx(off)


def test_failed_and_misnamed_cases_do_not_count_as_successes() -> None:
    case = load_cases(CASES / "exp2.yaml").cases[0]  # expects the person
    wrong = score(case, _events(final=(4.5, -0.9), stage=RequestStage.SUCCEEDED), elapsed_s=20)
    assert not wrong.target_named and not wrong.succeeded
    assert wrong.failure == "the reply does not name the person"
    failed = score(case, _events(final=None, stage=RequestStage.FAILED), elapsed_s=3)
    assert failed.outcome is RequestStage.FAILED and failed.error_m is None
    summary = summarise([wrong, failed])
    assert (summary.cases, summary.succeeded, summary.mean_error_m) == (2, 0, None)


def test_reports_are_written(tmp_path: Path) -> None:
    cases = load_cases(CASES / "exp2.yaml")
    results = [
        score(c, _events(final=(4.5, -0.9), stage=RequestStage.SUCCEEDED), elapsed_s=20)
        for c in cases.cases
    ]
    text = markdown(cases, results, "paper")
    assert "| Reach the mailbox | I have located the mailbox. | mailbox |" in text
    assert "paper 0.703" in text  # mean of its six rounded rows (it prints 0.704)
    data = json.loads(report_json(cases, results, "paper"))
    assert data["summary"]["cases"] == 6 and len(data["cases"]) == 6
    png = tmp_path / "plot.png"
    plot(load_world("exp2_person_mailbox"), cases, results, png)
    with Image.open(png) as image:
        assert image.width > 100 and image.height > 100


def test_cases_express_answers_and_mid_route_messages() -> None:
    cases = load_cases(CASES / "dialogue.yaml").cases
    answer, stop, change = cases
    assert [(f.when, f.say) for f in answer.then] == [(RequestStage.ASKING, "the left one")]
    assert stop.then[0].when is RequestStage.NAVIGATING and stop.then[0].after_m == 1.0
    assert stop.expect is RequestStage.CANCELED
    assert change.expect is RequestStage.SUCCEEDED
    canceled = score(stop, _events(final=None, stage=RequestStage.CANCELED), elapsed_s=9)
    assert canceled.succeeded and canceled.failure is None
    arrived = score(stop, _events(final=(4.5, -0.9), stage=RequestStage.SUCCEEDED), elapsed_s=9)
    assert not arrived.succeeded  # it should have stopped


def test_follow_ups_are_sent_once_each_in_order() -> None:
    then = load_cases(CASES / "dialogue.yaml").cases[1].then  # "stop" after 1 m
    due = _FollowUps(then)

    def at(left: float | None, stage: RequestStage = RequestStage.NAVIGATING) -> RequestEvent:
        progress = None
        if left is not None:
            progress = NavProgress(
                request_id="r",
                current_pose=Pose2D(x=0.0, y=0.0),
                distance_remaining=left,
                navigation_time_s=1.0,
                estimated_time_remaining_s=1.0,
                number_of_recoveries=0,
            )
        return RequestEvent(
            request_id="r", robot="bot1", seq=1, stage=stage, message="", progress=progress
        )

    assert due.due(at(None, RequestStage.GROUNDING)) is None
    assert due.due(at(5.0)) is None
    assert due.due(at(4.5)) is None  # 0.5 m driven
    assert due.due(at(3.9)) == then[0]
    assert due.due(at(3.0)) is None  # sent once


def test_a_bad_follow_up_names_the_field(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(
        "name: x\ncases:\n  - {id: a, prompt: hi, target: t, start: {x: 0, y: 0},\n"
        "     ground_truth: {x: 1, y: 1}, standoff_m: 0.3, then: [{when: succeeded, say: hi}]}\n"
    )
    with pytest.raises(CaseFileError, match="cases.0.then.0.when"):
        load_cases(path)
