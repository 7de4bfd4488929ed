"""The cases file: what to ask, from where, and what the right answer is.

```yaml
name: exp2                      # names the report
robot: bot1                     # the robot every case talks to
cases:
  - id: exp2-1
    prompt: "Reach the person"
    start: {x: 0.07, y: -0.05, yaw: 0.0}   # robot pose in map before the request
    target: person                          # the label the reply must name
    ground_truth: {x: 5.0, y: 1.0}          # the point the error is measured against
    standoff_m: 0.3                         # δ of the case (the paper's, for the record)
    navigate: true                          # false: estimate the goal only (Exp 1, 3)
    paper: {reply: "I have located the person.", estimate: {x: 4.44, y: 0.87},
            error_m: 0.575, time_s: 21, distance_m: 4.86}   # the paper's row, optional
    then:                                   # messages sent while the request runs, optional
      - {when: asking, say: "the left one"}             # the answer to its question
      - {when: navigating, after_m: 1.0, say: "stop"}   # a mid-route message
    expect: canceled                        # the outcome that counts as success (succeeded)
```

A ``then`` message goes on the request's chat socket once the request reaches stage ``when``
(``navigating``: once the robot has driven ``after_m`` along its route), each once, in order.
A message that starts a request of its own (a new destination) supersedes the first one: the
case then follows the new request to its end.

``ground_truth`` is what the paper measures its error against: the target's position in
Experiments 2 and 3, the ground-truth goal in Experiment 1. For a navigating case the error is
the distance from the robot's final pose to it (the paper's e_nav); for an estimate-only case,
from the estimated goal. ``target_position`` (defaults to ``ground_truth``) and
``target_radius_m`` give our stricter figure: the goal's distance to the ideal standoff goal,
δ + radius before the target's centre on the line from the start.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Self

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shared.errors import first_error
from shared.messages import RequestStage

SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""libyaml's safe loader where PyYAML has it: the pure-Python scanner's cost grows with the
square of the nesting, libyaml stops at 1000 levels."""


class _Spec(BaseModel):
    # Every number is a length, pose or time: YAML's .nan or .inf would make each error NaN.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class XY(_Spec):
    """A point on the floor, metres in the map frame."""

    x: float
    y: float


class StartPose(_Spec):
    """Where the robot stands before the request."""

    x: float
    y: float
    yaw: float = 0.0


class PaperRow(_Spec):
    """The paper's figures for the same case, set beside ours in the report."""

    reply: str | None = None
    estimate: XY | None = None
    """Estimated goal (estimate-only cases) or final robot pose (navigating cases)."""
    error_m: float | None = None
    time_s: float | None = None
    distance_m: float | None = None


class FollowUp(_Spec):
    """A message sent while the case's request runs: an answer, or a word mid-route."""

    when: Literal[RequestStage.ASKING, RequestStage.NAVIGATING]
    say: str = Field(min_length=1)
    after_m: float = Field(default=0.0, ge=0.0)
    """``navigating``: send once the robot has driven this far along its route."""


class Case(_Spec):
    """One request and its expected outcome."""

    id: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    prompt: str = Field(min_length=1)
    start: StartPose
    target: str = Field(min_length=1)
    ground_truth: XY
    target_position: XY | None = None
    target_radius_m: float = Field(default=0.0, ge=0.0)
    standoff_m: float = Field(ge=0.0)
    navigate: bool = True
    paper: PaperRow | None = None
    then: list[FollowUp] = Field(default_factory=list)
    expect: Literal[RequestStage.SUCCEEDED, RequestStage.CANCELED, RequestStage.FAILED] = (
        RequestStage.SUCCEEDED
    )
    """The outcome that counts as the case's success ("stop" mid-route: ``canceled``)."""

    @property
    def target_xy(self) -> XY:
        """The target's true position (``ground_truth`` unless given apart)."""
        return self.target_position or self.ground_truth


class CaseFile(_Spec):
    """A named set of cases for one robot."""

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    robot: str = "bot1"
    description: str = ""
    cases: list[Case] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique_ids(self) -> Self:
        ids = [c.id for c in self.cases]
        if len(set(ids)) != len(ids):
            raise ValueError(f"case ids must be unique: {ids}")
        return self


class CaseFileError(ValueError):
    """A cases file that cannot be read; the message names the file and the field."""


def load_cases(path: Path) -> CaseFile:
    """Read and validate a cases file."""
    try:
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=SAFE_LOADER)
    except (OSError, yaml.YAMLError, ValueError, RecursionError) as exc:
        # ValueError: not UTF-8, or a number of more digits than int() takes; RecursionError:
        # nesting deeper than the pure-Python composer recurses.
        raise CaseFileError(f"{path}: cannot read: {exc}") from exc
    try:
        return CaseFile.model_validate(data)
    except ValidationError as exc:
        raise CaseFileError(f"{path}: {first_error(exc, 'file')}") from None
