"""Several alike, a missing attribute, and the look on arrival: what to ask, what to say.

Pure: detections, their grounded depths and the image's width in; questions, choices and
replies out. The pipeline asks the services and the user.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from coordinator.core.intent import Choice
from shared.messages import ArrivalCheck, Detection, Question, QuestionOption

NUMBERS = ("no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")


@dataclass(frozen=True)
class Candidate:
    """One visible instance of the target, and how far the camera is from it (grounding)."""

    index: int
    """Its index in the VLM's detections."""
    detection: Detection
    distance_m: float | None = None


def area(detection: Detection) -> float:
    """The detection's box area (px²): the largest boxes are grounded first."""
    box = detection.bbox
    return (box.x_max - box.x_min) * (box.y_max - box.y_min)


def plural(label: str) -> str:
    """An English plural good enough for object labels ("chair" -> "chairs")."""
    irregular = {"person": "people", "man": "men", "woman": "women", "child": "children"}
    head, _, last = label.rpartition(" ")
    if last in irregular:
        word = irregular[last]
    elif last.endswith(("s", "x", "z", "ch", "sh")):
        word = last + "es"
    elif last.endswith("y") and last[-2:-1] not in tuple("aeiou"):
        word = last[:-1] + "ies"
    else:
        word = last + "s"
    return f"{head} {word}" if head else word


def sides(candidates: Sequence[Candidate], width: int) -> list[str | None]:
    """Each candidate's side in the image (left, middle, right); None where two share one."""
    centres = [c.detection.bbox.center[0] for c in candidates]
    order = sorted(range(len(candidates)), key=lambda i: centres[i])
    named: list[str | None] = [None] * len(candidates)
    if len(candidates) in (2, 3):
        names = ("left", "right") if len(candidates) == 2 else ("left", "middle", "right")
        for name, i in zip(names, order, strict=True):
            named[i] = name
    else:
        thirds = [
            "left" if u < width / 3 else "right" if u > 2 * width / 3 else "middle" for u in centres
        ]
        for i, side in enumerate(thirds):
            named[i] = side if thirds.count(side) == 1 else None
    return named


def pick_by_distance(candidates: Sequence[Candidate], word: str) -> int | None:
    """The detection index the distance word picks (None: no candidate has a distance)."""
    known = [c for c in candidates if c.distance_m is not None]
    if not known:
        return None
    key = lambda c: c.distance_m or 0.0  # noqa: E731 - the one key of both ends
    chosen = min(known, key=key) if word == "nearest" else max(known, key=key)
    return chosen.index


def _describe(candidate: Candidate, side: str | None) -> str:
    words = (candidate.detection.description or candidate.detection.label).strip()
    where = f" on the {side}" if side else ""
    far = f", {candidate.distance_m:.1f} m away" if candidate.distance_m is not None else ""
    return f"the {words}{where}{far}"


def several_question(
    label: str, candidates: Sequence[Candidate], width: int, timeout_s: float
) -> tuple[Question, list[Choice]]:
    """Ask which of several alike: "I see two chairs: the red chair on the left, 3.1 m away,
    or the green chair on the right, 4.0 m away?"."""
    named = sides(candidates, width)
    options = [_describe(c, side) for c, side in zip(candidates, named, strict=True)]
    count = NUMBERS[len(candidates)] if len(candidates) < len(NUMBERS) else str(len(candidates))
    listed = ", ".join(options[:-1]) + f", or {options[-1]}"
    question = Question(
        text=f"I see {count} {plural(label)}: {listed}?",
        options=[
            QuestionOption(index=c.index, label=o) for c, o in zip(candidates, options, strict=True)
        ],
        timeout_s=timeout_s,
    )
    return question, _choices(candidates, named)


def unmet_question(
    unmet: str, candidates: Sequence[Candidate], width: int, timeout_s: float
) -> tuple[Question, list[Choice]]:
    """Say what the request asks for is not there, and ask whether to go to what is."""
    named = sides(candidates, width) if len(candidates) > 1 else [None]
    said = unmet.strip().rstrip(".")
    said = said[:1].upper() + said[1:]
    if len(candidates) == 1:
        text = f"{said}. Shall I go there anyway?"
        options = [f"Yes, go to {_describe(candidates[0], None)}"]
    else:
        options = [_describe(c, side) for c, side in zip(candidates, named, strict=True)]
        text = f"{said}. Shall I go to one of them anyway: " + ", or ".join(options) + "?"
    question = Question(
        text=text,
        options=[
            QuestionOption(index=c.index, label=o) for c, o in zip(candidates, options, strict=True)
        ],
        timeout_s=timeout_s,
    )
    return question, _choices(candidates, named)


def _choices(candidates: Sequence[Candidate], named: Sequence[str | None]) -> list[Choice]:
    return [
        Choice(
            index=c.index,
            side=side,
            distance_m=c.distance_m,
            words=c.detection.description or c.detection.label,
        )
        for c, side in zip(candidates, named, strict=True)
    ]


@dataclass(frozen=True)
class ArrivalView:
    """The target as seen on arrival: its detection and grounded depth."""

    detection: Detection
    depth_m: float | None


def in_front(view: ArrivalView, width: int, max_depth_m: float) -> bool:
    """Whether the target is in front of the robot: its box reaches the image's middle third
    and it is no farther than ``max_depth_m`` (the standoff, with a tolerance)."""
    box = view.detection.bbox
    centred = box.x_max > width / 3 and box.x_min < 2 * width / 3
    near = view.depth_m is not None and view.depth_m <= max_depth_m
    return centred and near


def most_central(detections: Sequence[Detection], width: int) -> int | None:
    """Index of the detection whose box centre is nearest the image's middle (None: none)."""
    if not detections:
        return None
    return min(range(len(detections)), key=lambda i: abs(detections[i].bbox.center[0] - width / 2))


def missed_arrival(label: str, seen: ArrivalView | None, instead: str) -> ArrivalCheck:
    """The arrival check when the target is not in front: where it was seen, if at all, and
    ``instead``, what the VLM sees there (may be empty)."""
    why = "it is not in front of me" if seen is not None else "I don't see it in front of me"
    return ArrivalCheck(
        verified=False,
        reply=f"I arrived where I expected the {label}, but {why}."
        + (f" {instead}" if instead else ""),
        detection=seen.detection if seen is not None else None,
    )


def unchecked_arrival(label: str, why: str) -> ArrivalCheck:
    """The arrival check that could not look: say so, do not claim either way."""
    return ArrivalCheck(
        verified=False,
        reply=f"I arrived where I expected the {label}, but could not check that it is in "
        f"front of me: {why}",
    )
