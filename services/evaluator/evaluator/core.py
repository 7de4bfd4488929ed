"""Scoring a case from what the system reported, and summarising a run. Pure: no I/O."""

from __future__ import annotations

import math
from collections.abc import Sequence

from pydantic import BaseModel, ConfigDict

from evaluator.cases import XY, Case, CaseFile
from shared.messages import Pose2D, RequestEvent, RequestStage


class CaseResult(BaseModel):
    """What happened in one case, in the paper's columns and ours."""

    model_config = ConfigDict(extra="forbid")

    id: str
    prompt: str
    navigate: bool
    start: Pose2D
    expected_target: str
    outcome: RequestStage
    expected_outcome: RequestStage = RequestStage.SUCCEEDED
    reply: str | None
    detected: str | None
    target_named: bool
    """Whether the reply (or the detection) names the expected target."""
    estimate: XY | None
    """The goal the system estimated."""
    final_pose: Pose2D | None
    error_m: float | None
    """The paper's error: final pose (navigating) or estimate (estimate-only) to ground truth."""
    goal_error_m: float | None
    """Our stricter error: the estimated goal to the ideal standoff goal."""
    time_s: float
    distance_m: float
    trajectory: list[XY]
    failure: str | None = None

    @property
    def succeeded(self) -> bool:
        """The request ended as expected (succeeded: and named the right target)."""
        if self.outcome is not self.expected_outcome:
            return False
        return self.target_named or self.outcome is not RequestStage.SUCCEEDED


class Summary(BaseModel):
    """Means over a run, as the paper reports them."""

    model_config = ConfigDict(extra="forbid")

    cases: int
    succeeded: int
    success_rate: float
    mean_error_m: float | None
    mean_goal_error_m: float | None
    mean_time_s: float | None
    mean_distance_m: float | None


def distance(a: XY, b: XY) -> float:
    """Euclidean distance of two floor points."""
    return math.hypot(a.x - b.x, a.y - b.y)


def ideal_goal(case: Case) -> XY:
    """The point δ + radius before the target's centre on the line from the start pose."""
    target = case.target_xy
    dx, dy = target.x - case.start.x, target.y - case.start.y
    length = math.hypot(dx, dy)
    if length == 0.0:
        return target
    back = min(length, case.standoff_m + case.target_radius_m)
    return XY(x=target.x - dx / length * back, y=target.y - dy / length * back)


def path_length(points: Sequence[XY]) -> float:
    """Length of the polyline through ``points``."""
    return sum(distance(a, b) for a, b in zip(points, points[1:], strict=False))


def score(case: Case, events: Sequence[RequestEvent], *, elapsed_s: float) -> CaseResult:
    """Score one case from the request's events (in order, ending in a terminal one)."""
    start = Pose2D(x=case.start.x, y=case.start.y, yaw=case.start.yaw)
    last = events[-1] if events else None
    outcome = last.stage if last is not None and last.stage.terminal else RequestStage.FAILED
    reply = next((e.reply for e in events if e.reply), None)
    detection = next((e.detection for e in events if e.detection is not None), None)
    estimate_msg = next((e.goal for e in events if e.goal is not None), None)
    estimate = (
        XY(x=estimate_msg.goal.position.x, y=estimate_msg.goal.position.y)
        if estimate_msg is not None
        else None
    )
    trajectory = [XY(x=start.x, y=start.y)]
    for e in events:
        if e.progress is not None:
            trajectory.append(XY(x=e.progress.current_pose.x, y=e.progress.current_pose.y))
    final_pose = last.result.final_pose if last is not None and last.result else None
    if final_pose is not None:
        trajectory.append(XY(x=final_pose.x, y=final_pose.y))
    label = case.target.lower()
    named = bool(
        (reply and label in reply.lower()) or (detection and detection.label.lower() == label)
    )
    if case.navigate:
        reached = XY(x=final_pose.x, y=final_pose.y) if final_pose is not None else None
    else:
        reached = estimate
    failure = None
    if outcome is not case.expect and last is not None:
        failure = last.error.message if last.error else last.message
    elif outcome is RequestStage.SUCCEEDED and not named:
        failure = f"the reply does not name the {case.target}"
    return CaseResult(
        id=case.id,
        prompt=case.prompt,
        navigate=case.navigate,
        start=start,
        expected_target=case.target,
        outcome=outcome,
        expected_outcome=case.expect,
        reply=reply,
        detected=detection.label if detection else None,
        target_named=named,
        estimate=estimate,
        final_pose=final_pose,
        error_m=distance(reached, case.ground_truth) if reached is not None else None,
        goal_error_m=distance(estimate, ideal_goal(case)) if estimate is not None else None,
        time_s=elapsed_s,
        distance_m=path_length(trajectory) if case.navigate else 0.0,
        trajectory=trajectory,
        failure=failure,
    )


def _mean(values: Sequence[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return sum(present) / len(present) if present else None


def summarise(results: Sequence[CaseResult]) -> Summary:
    """Means over the cases that succeeded (as the paper's), and the success rate over all."""
    good = [r for r in results if r.succeeded]
    return Summary(
        cases=len(results),
        succeeded=len(good),
        success_rate=len(good) / len(results) if results else 0.0,
        mean_error_m=_mean([r.error_m for r in good]),
        mean_goal_error_m=_mean([r.goal_error_m for r in good]),
        mean_time_s=_mean([r.time_s for r in good]),
        mean_distance_m=_mean([r.distance_m for r in good if r.navigate]),
    )


def paper_summary(cases: CaseFile) -> Summary | None:
    """The paper's means for the same cases, when the cases file carries its rows."""
    rows = [c.paper for c in cases.cases]
    if not all(rows):
        return None
    return Summary(
        cases=len(rows),
        succeeded=len(rows),
        success_rate=1.0,
        mean_error_m=_mean([r.error_m for r in rows if r]),
        mean_goal_error_m=None,
        mean_time_s=_mean([r.time_s for r in rows if r]),
        mean_distance_m=_mean([r.distance_m for r in rows if r]),
    )
