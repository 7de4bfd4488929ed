"""A request's pipeline over the bus: capture, locate (vlm), ground (grounding), navigate.

Runs on its own worker thread per request. Every way out of :meth:`RequestPipeline.run` leaves
the request in a terminal stage: each step's failure ends it ``failed`` with the step's error,
a cancel ends it ``canceled``, and an unexpected exception ends it ``failed`` / ``internal``.
"""

from __future__ import annotations

import logging
import time
from contextlib import suppress

from coordinator.adapters.arrival import Arrivals, Target
from coordinator.adapters.grounding import ground
from coordinator.adapters.memory import MemoryKeeper
from coordinator.adapters.navigation import Navigation
from coordinator.adapters.robot import RobotLink
from coordinator.adapters.search import NotInView
from coordinator.adapters.vision import Vision
from coordinator.config import CoordinatorSettings
from coordinator.core.dialogue import (
    Candidate,
    area,
    pick_by_distance,
    several_question,
    unmet_question,
)
from coordinator.core.frames import Capture, CaptureError
from coordinator.core.intent import distance_word
from coordinator.core.lifecycle import RequestRun
from coordinator.core.memory import ago, approach_goal
from shared import keys
from shared.bus import Bus, BusError
from shared.messages import (
    Detection,
    ErrorCode,
    ErrorInfo,
    GoalEstimate,
    LocateQuery,
    LocateResult,
    NavGoal,
    RememberedObject,
    RequestStage,
)

log = logging.getLogger(__name__)

REMEMBERED_STANDOFF_M = 0.8
"""How far short of a remembered object the robot stops (it is not in view: no depth to
measure a standoff from)."""


class RequestPipeline:
    """Drives requests through the other langnav services."""

    def __init__(self, bus: Bus, settings: CoordinatorSettings, memory: MemoryKeeper) -> None:
        self._bus = bus
        self._settings = settings
        self._memory = memory
        self._vision = Vision(bus, settings)
        self._not_in_view = NotInView(bus, settings, memory)
        self._arrivals = Arrivals(bus, settings, self._vision)
        self._navigation = Navigation(bus, settings, self._arrivals.arrived)

    def run(self, link: RobotLink, run: RequestRun) -> None:
        """Take ``run`` from ``accepted`` to a terminal stage."""
        try:
            self._run(link, run)
        except Exception:
            log.exception("%s: request %s failed unexpectedly", link.name, run.request_id)
            self._internal(link, run)

    def _internal(self, link: RobotLink, run: RequestRun) -> None:
        """End a request whose pipeline raised, truthfully about whether the robot may move."""
        if run.stage is not RequestStage.NAVIGATING:
            run.fail(
                ErrorInfo(code=ErrorCode.INTERNAL, message="The coordinator hit an internal error")
            )
            return
        # The robot may have the goal and nobody follows it any more.
        self._navigation.abandon(link, run)

    def _run(self, link: RobotLink, run: RequestRun) -> None:
        """The stages in turn; each returns None once it has ended the request."""
        view = self._capture(link, run)
        if view is None:
            return
        chosen = self._locate(link, run, view)
        if chosen is None:
            return
        view, detection, estimate = chosen
        if estimate is None:
            estimate = self._ground(link, run, view, detection)
        if estimate is None:
            return
        self._memory.remember(link, view, detection, estimate)
        self._drive(link, run, detection, estimate)

    def go_to(self, link: RobotLink, run: RequestRun, goal: NavGoal, message: str) -> None:
        """Drive ``run`` straight to a goal known without looking ("go back"), as :meth:`run`."""
        try:
            if run.advance(RequestStage.NAVIGATING, message):
                self._navigation.navigate(link, run, goal)
        except Exception:
            log.exception("%s: request %s failed unexpectedly", link.name, run.request_id)
            self._internal(link, run)

    def resume(self, link: RobotLink, run: RequestRun) -> None:
        """Follow a restored navigating request's goal on the robot to its end (blocks: run it
        on a worker, as :meth:`run`)."""
        try:
            self._navigation.resume(link, run)
        except Exception:
            log.exception("%s: resuming request %s failed", link.name, run.request_id)
            run.fail(
                ErrorInfo(
                    code=ErrorCode.STOP_UNCONFIRMED,
                    message="The coordinator could not follow the robot after a restart: "
                    "the robot may still be moving",
                )
            )

    def _capture(self, link: RobotLink, run: RequestRun) -> Capture | None:
        """Stage ``capturing``: the robot's latest RGB-D pair and its pose in the map."""
        if not run.advance(RequestStage.CAPTURING, "Looking through the robot's camera"):
            return None
        return self._look(link, run)

    def _locate(
        self, link: RobotLink, run: RequestRun, view: Capture
    ) -> tuple[Capture, Detection, GoalEstimate | None] | None:
        """Stage ``locating`` (and ``asking``): which object in the colour image the request
        means, with its goal when choosing needed it; not in view, what the memory holds, else
        a look around (``NotInView``: then the view it was found in)."""
        if not run.advance(RequestStage.LOCATING, "Asking the vision model what you mean"):
            return None
        located = self._ask(link, run, view)
        if located is None:
            return None
        if not located.found or not located.detections:
            outcome = self._not_in_view.find(
                link,
                run,
                view,
                located,
                lambda again: self._ask(link, run, again),
                lambda: self._look(link, run, after=time.monotonic()),
            )
            if outcome is None:
                return None
            if isinstance(outcome, RememberedObject):
                self._go_remembered(link, run, view, outcome)
                return None
            view, located = outcome
        chosen = self._choose(link, run, view, located)
        if chosen is None:
            return None
        detection = located.detections[chosen[0]]
        if not run.advance(
            RequestStage.GROUNDING,
            f"Found the {detection.label}; working out where it is",
            reply=located.reply,
            detection=detection,
        ):
            return None
        return view, detection, chosen[1]

    def _ask(self, link: RobotLink, run: RequestRun, view: Capture) -> LocateResult | None:
        """Ask the vlm for the request's target in ``view`` (None: the request has ended)."""
        query = LocateQuery(
            request_id=run.request_id, text=run.text, compressed=link.config.color_compressed
        )
        try:
            return self._vision.ask_vlm(link, run, keys.vlm_locate(), LocateResult, view, query)
        except BusError as exc:
            run.fail(self._vision.vlm_error(exc))
            return None

    def _look(
        self, link: RobotLink, run: RequestRun, *, after: float | None = None
    ) -> Capture | None:
        """A capture (one taken after ``after``: after a turn); None once it failed the request."""
        try:
            return self._vision.look(link, after=after)
        except CaptureError as exc:
            run.fail(exc.error)
            return None

    def _go_remembered(
        self, link: RobotLink, run: RequestRun, view: Capture, obj: RememberedObject
    ) -> None:
        """Drive to where the memory has ``obj``, saying so (it is not in view)."""
        here = view.base_in_map or view.camera_to_map.translation
        goal = approach_goal(
            (here.x, here.y), obj.position, REMEMBERED_STANDOFF_M, link.config.map_frame
        )
        who = "" if obj.robot == link.name else f" ({obj.robot} saw it)"
        said = f"I saw a {obj.label} {ago(time.time() - obj.seen_at)}{who}, going there."
        where = f"({obj.position.x:.2f}, {obj.position.y:.2f})"
        if not run.advance(
            RequestStage.GROUNDING,
            f"The {obj.label} is not in view; I remember one at {where}",
            reply=said,
        ):
            return
        if not run.navigate:
            run.succeed(f"The {obj.label} I remember is at {where}; staying here, as asked")
            return
        if not run.advance(RequestStage.NAVIGATING, f"Going to the {obj.label} I saw at {where}"):
            return
        target = Target(obj.label, obj.description or obj.label, REMEMBERED_STANDOFF_M)
        self._navigate(link, run, goal, target)

    def _choose(
        self, link: RobotLink, run: RequestRun, view: Capture, located: LocateResult
    ) -> tuple[int, GoalEstimate | None] | None:
        """Which detection: the VLM's pick, the nearest or farthest by grounding's depth when
        the words say so, or the user's answer to a question (None: the request ended)."""
        detections = located.detections
        word = distance_word(run.text) if len(detections) > 1 else None
        selected = located.selected
        if selected is None and len(detections) == 1:
            selected = 0
        if located.unmet is None and word is None and selected is not None:
            return selected, None
        settings = self._settings
        ranked = sorted(range(len(detections)), key=lambda i: -area(detections[i]))
        estimates: dict[int, GoalEstimate] = {}
        for i in ranked[: settings.max_choices]:
            with suppress(BusError, ValueError):
                estimates[i] = self._estimate(link, run, view, detections[i])
        candidates = [
            Candidate(
                index=i,
                detection=detections[i],
                distance_m=estimates[i].depth_m if i in estimates else None,
            )
            for i in sorted(ranked[: settings.max_choices])
        ]
        if located.unmet is None and word is not None:
            picked = pick_by_distance(candidates, word)
            if picked is not None:
                return picked, estimates.get(picked)
        width = view.intrinsics.width
        timeout = settings.question_timeout_s
        if located.unmet is not None:
            question, choices = unmet_question(located.unmet, candidates, width, timeout)
        else:
            label = located.target or detections[ranked[0]].label
            question, choices = several_question(label, candidates, width, timeout)
        if not run.ask(question, choices, reply=located.reply):
            return None
        answer = run.wait_answer(timeout)
        if answer is None:
            run.end_canceled(f"No answer within {timeout:g} s: not going anywhere")
            return None
        return answer, estimates.get(answer)

    def _estimate(
        self, link: RobotLink, run: RequestRun, view: Capture, detection: Detection
    ) -> GoalEstimate:
        """Ask grounding for the detection's goal; raises BusError, or ValueError when the
        depth image is unusable."""
        return ground(self._bus, self._settings, link, view, detection, run.request_id)

    def _ground(
        self, link: RobotLink, run: RequestRun, view: Capture, detection: Detection
    ) -> GoalEstimate | None:
        """Stage ``grounding``: the detection's box and depth to a navigation goal in the map."""
        if view.base_in_map is None:
            log.warning(
                "%s: no %s in %s at the image stamp; grounding measures from the camera",
                link.name,
                link.config.base_frame,
                link.config.map_frame,
            )
        try:
            return self._estimate(link, run, view, detection)
        except ValueError as exc:
            run.fail(
                ErrorInfo(
                    code=ErrorCode.INVALID_DEPTH,
                    message=f"The robot's depth image is unusable: {exc}",
                )
            )
        except BusError as exc:
            run.fail(exc.error)
        return None

    def _drive(
        self, link: RobotLink, run: RequestRun, detection: Detection, estimate: GoalEstimate
    ) -> None:
        """Stage ``navigating``, or success right away when the request only asked for the goal."""
        position = estimate.goal.position
        if not run.navigate:
            run.succeed(
                f"The goal for the {detection.label} is at ({position.x:.2f}, {position.y:.2f}); "
                "staying here, as asked",
                goal=estimate,
            )
            return
        message = (
            f"The {detection.label} is right here, within {estimate.standoff_m:.2f} m; turning "
            "to face it"
            if estimate.reached
            else f"Going to the {detection.label} at ({position.x:.2f}, {position.y:.2f})"
        )
        if not run.advance(RequestStage.NAVIGATING, message, goal=estimate):
            return
        words = detection.description or detection.label
        self._navigate(
            link, run, estimate.goal, Target(detection.label, words, estimate.standoff_m)
        )

    def _navigate(self, link: RobotLink, run: RequestRun, goal: NavGoal, target: Target) -> None:
        """Stage ``navigating``'s drive, and the look for ``target`` on arrival."""
        with self._arrivals.expecting(run, target):
            self._navigation.navigate(link, run, goal)
