"""A request's pipeline over the bus: capture, locate (vlm), ground (grounding), navigate.

Runs on its own worker thread per request. Every way out of :meth:`RequestPipeline.run` leaves
the request in a terminal stage: each step's failure ends it ``failed`` with the step's error,
a cancel ends it ``canceled``, and an unexpected exception ends it ``failed`` / ``internal``.
"""

from __future__ import annotations

import logging
import queue
import time
from contextlib import suppress
from dataclasses import dataclass

from coordinator.adapters.grounding import ground
from coordinator.adapters.memory import MemoryKeeper
from coordinator.adapters.robot import NavigatorChange, NavMessage, RobotGoalStatus, RobotLink
from coordinator.adapters.search import NotInView, navigator_error
from coordinator.config import CoordinatorSettings
from coordinator.core.dialogue import (
    ArrivalView,
    Candidate,
    in_front,
    most_central,
    pick_by_distance,
    several_question,
    unmet_question,
)
from coordinator.core.frames import Capture, CaptureError, capture
from coordinator.core.intent import distance_word
from coordinator.core.lifecycle import RequestRun
from coordinator.core.memory import ago, approach_goal
from shared import keys
from shared.action import goal_id_bytes
from shared.bus import Bus, BusError, Cancellation, query_model
from shared.messages import (
    ArrivalCheck,
    CancelReply,
    DescribeQuery,
    Detection,
    ErrorCode,
    ErrorInfo,
    GoalEstimate,
    LocateQuery,
    LocateResult,
    M,
    NavGoal,
    NavigateAccepted,
    NavigateCommand,
    NavOutcome,
    NavProgress,
    NavResult,
    RememberedObject,
    RequestStage,
    SceneDescription,
    encode,
)
from shared.ros import GoalStatus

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
        self._not_in_view = NotInView(bus, settings, memory)
        self._arrivals: dict[str, _Target] = {}
        """Navigating requests -> what to look for on arrival."""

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
        # The robot may have the goal and nobody follows it any more: ask it to stop, but
        # do not claim that it did.
        goal = run.goal_id
        if not self._cancel_navigation(link, run) and goal is not None:
            with suppress(ValueError):
                link.cancel_at_robot(
                    goal_id_bytes(goal), timeout=self._settings.nav_cancel_timeout_s
                )
        run.fail(
            ErrorInfo(
                code=ErrorCode.STOP_UNCONFIRMED,
                message="The coordinator hit an internal error while the robot was on its "
                "way; it asked the robot to stop but cannot confirm it: it may still be moving",
            )
        )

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
                self._navigate(link, run, goal)
        except Exception:
            log.exception("%s: request %s failed unexpectedly", link.name, run.request_id)
            self._internal(link, run)

    def _capture(self, link: RobotLink, run: RequestRun) -> Capture | None:
        """Stage ``capturing``: the robot's latest RGB-D pair and its pose in the map."""
        if not run.advance(RequestStage.CAPTURING, "Looking through the robot's camera"):
            return None
        try:
            return self.look(link)
        except CaptureError as exc:
            run.fail(exc.error)
            return None

    def look(self, link: RobotLink, *, after: float | None = None) -> Capture:
        """The robot's newest RGB-D pair (one received after ``after``, monotonic, if given)
        and where its camera was; raises :class:`CaptureError`."""
        settings = self._settings
        if after is not None:
            link.frames.wait_newer(after, settings.frame_wait_s)
        return capture(
            link.frames,
            link.tf,
            map_frame=link.config.map_frame,
            max_age_s=settings.frame_max_age_s,
            # Just after start-up the robot's first frames may still be on their way.
            wait_s=settings.frame_wait_s
            if link.frames.latest() is not None
            else settings.first_frame_wait_s,
            base_frame=link.config.base_frame,
        )

    def ask_vlm(
        self,
        link: RobotLink,
        run: RequestRun | None,
        key: str,
        reply_type: type[M],
        view: Capture,
        query: LocateQuery | DescribeQuery,
        *,
        timeout: float | None = None,
    ) -> M | None:
        """Ask the vlm about ``view``'s colour image; None once ``run`` was stopped meanwhile.

        Raises :class:`BusError` (see :meth:`vlm_error`).
        """
        abandon = Cancellation()
        if run is not None:
            run.on_stop(abandon.cancel)  # a canceled or preempted request frees its thread
        try:
            return query_model(
                self._bus,
                key,
                reply_type,
                view.pair.color.cdr,
                attachment=encode(query),
                timeout=timeout or self._settings.vlm_timeout_s,
                service="vlm",
                cancel=abandon,
            )
        except BusError:
            if abandon.cancelled:
                # Nobody wants the answer: let the vlm drop it and free its VLM server slot.
                self._bus.publish(keys.vlm_cancel(query.request_id), b"", reliable=True)
                return None
            raise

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
                lambda: self._recapture(link, run),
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
            return self.ask_vlm(link, run, keys.vlm_locate(), LocateResult, view, query)
        except BusError as exc:
            run.fail(self.vlm_error(exc))
            return None

    def _recapture(self, link: RobotLink, run: RequestRun) -> Capture | None:
        """A capture taken after now (after a turn); None once it failed the request."""
        try:
            return self.look(link, after=time.monotonic())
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
        words = obj.description or obj.label
        self._arrivals[run.request_id] = _Target(obj.label, words, REMEMBERED_STANDOFF_M)
        try:
            self._navigate(link, run, goal)
        finally:
            self._arrivals.pop(run.request_id, None)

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
        ranked = sorted(range(len(detections)), key=lambda i: -_area(detections[i]))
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
        self._arrivals[run.request_id] = _Target(detection.label, words, estimate.standoff_m)
        try:
            self._navigate(link, run, estimate.goal)
        finally:
            self._arrivals.pop(run.request_id, None)

    # ------------------------------------------------------------ arrival

    def _arrived(self, link: RobotLink, run: RequestRun, result: NavResult) -> None:
        """End a navigation that ended: on success, look whether the target is in front."""
        target = self._arrivals.get(run.request_id)
        if (
            result.outcome is not NavOutcome.SUCCEEDED
            or target is None
            or not self._settings.arrival_check
        ):
            run.finish_navigation(result)
            return
        run.finish_navigation(result, arrival=self._check_arrival(link, run, target))

    def _check_arrival(self, link: RobotLink, run: RequestRun, target: _Target) -> ArrivalCheck:
        """Take a new frame, find the target in it, and judge whether it is in front."""
        label, words = target.label, target.words
        try:
            view = self.look(link, after=time.monotonic())
            query = LocateQuery(
                request_id=run.request_id,
                text=f"the {words}",
                compressed=link.config.color_compressed,
            )
            located = self.ask_vlm(link, None, keys.vlm_locate(), LocateResult, view, query)
        except CaptureError as exc:
            return _unchecked(label, exc.error.message)
        except BusError as exc:
            return _unchecked(label, self.vlm_error(exc).message)
        assert located is not None  # asked without a run to stop it
        width = view.intrinsics.width
        seen: ArrivalView | None = None
        if located.found and located.detections:
            index = located.selected
            if index is None:
                index = most_central(located.detections, width)
            if index is not None:
                detection = located.detections[index]
                depth: float | None = None
                with suppress(BusError, ValueError):
                    depth = self._estimate(link, run, view, detection).depth_m
                seen = ArrivalView(detection, depth)
        limit = target.standoff_m + self._settings.arrival_tolerance_m
        if seen is not None and in_front(seen, width, limit):
            return ArrivalCheck(
                verified=True, reply=f"I'm at the {label}.", detection=seen.detection
            )
        instead = self._describe_for(link, run, view)
        why = "it is not in front of me" if seen is not None else "I don't see it in front of me"
        return ArrivalCheck(
            verified=False,
            reply=f"I arrived where I expected the {label}, but {why}."
            + (f" {instead}" if instead else ""),
            detection=seen.detection if seen is not None else None,
        )

    def _describe_for(self, link: RobotLink, run: RequestRun, view: Capture) -> str:
        """What the VLM sees in ``view``, for the user; empty when it cannot say."""
        query = DescribeQuery(request_id=run.request_id, compressed=link.config.color_compressed)
        try:
            scene = self.ask_vlm(link, None, keys.vlm_describe(), SceneDescription, view, query)
        except BusError as exc:
            log.info("%s: no description of the arrival view: %s", link.name, exc.error.message)
            return ""
        return scene.reply.strip() if scene is not None else ""

    def vlm_error(self, exc: BusError) -> ErrorInfo:
        """Say why the vlm gave no answer: too slow, gone, or its own error."""
        if exc.error.code is not ErrorCode.SERVICE_UNAVAILABLE:
            return exc.error
        if exc.timed_out:
            return ErrorInfo(
                code=ErrorCode.VLM_TIMEOUT,
                message="The vision model did not answer within "
                f"{self._settings.vlm_timeout_s:g} s",
            )
        if not self._bus.alive(keys.alive("vlm"), timeout=0.5):
            return ErrorInfo(code=ErrorCode.VLM_UNAVAILABLE, message="No vlm service is running")
        return ErrorInfo(
            code=ErrorCode.VLM_UNAVAILABLE,
            message="The vlm service stopped before it answered; please ask again",
        )

    # ------------------------------------------------------------ navigation

    def _navigate(self, link: RobotLink, run: RequestRun, goal: NavGoal) -> None:
        # Open the inbox before sending: the navigator may publish as soon as Nav2 accepts.
        with link.nav.inbox(run.request_id) as inbox:
            run.on_stop(lambda: inbox.put(None))
            command = NavigateCommand(request_id=run.request_id, goal=goal)
            try:
                accepted = self._command(link, command)
            except BusError as exc:
                error = navigator_error(self._bus, exc, what="the goal", motion="moving")
                if error.code is ErrorCode.STOP_UNCONFIRMED:
                    # No answer does not mean no goal: make sure the robot does not drive off.
                    self._cancel_navigation(link, run)
                self._not_navigating(run, error)
                return
            if not accepted.accepted:
                self._not_navigating(
                    run,
                    accepted.error
                    or ErrorInfo(
                        code=ErrorCode.NAVIGATION_REJECTED, message="The navigator refused the goal"
                    ),
                )
                return
            goal_id = self._goal_bytes(link, run, accepted.goal_id)
            self._follow(link, run, inbox, goal_id)

    def resume(self, link: RobotLink, run: RequestRun) -> None:
        """Follow a restored navigating request's goal on the robot to its end (blocks: run it
        on a worker, as :meth:`run`). A navigator is asked to adopt the goal; without one the
        robot's own action status says how it ends."""
        try:
            # The inbox first: the robot's status of the goal is handed over once it is open.
            with link.nav.inbox(run.request_id) as inbox:
                goal_id = self._goal_bytes(link, run, run.goal_id)
                if goal_id is None:
                    # Killed while the navigator was sending the goal: the robot may have it,
                    # and nothing here can follow it. Stop it (the navigator knows the request)
                    # and say whether that was confirmed.
                    run.request_cancel("the coordinator restarted while the goal was being sent")
                    self._stop(link, run, inbox, None, why=run.cancel_reason or "restart")
                    return
                run.on_stop(lambda: inbox.put(None))
                if not self._adopt(link, run):
                    run.notice("Following the robot's own status: no navigator took over the goal")
                self._follow(link, run, inbox, goal_id)
        except Exception:
            log.exception("%s: resuming request %s failed", link.name, run.request_id)
            run.fail(
                ErrorInfo(
                    code=ErrorCode.STOP_UNCONFIRMED,
                    message="The coordinator could not follow the robot after a restart: "
                    "the robot may still be moving",
                )
            )

    def _goal_bytes(self, link: RobotLink, run: RequestRun, goal_id: str | None) -> bytes | None:
        if goal_id is None:
            return None
        try:
            raw = goal_id_bytes(goal_id)
        except ValueError:
            log.warning(
                "%s: request %s has an unreadable goal id %r", link.name, run.request_id, goal_id
            )
            return None
        run.attach_goal(goal_id)
        link.nav.watch_goal(run.request_id, raw)
        return raw

    def _command(self, link: RobotLink, command: NavigateCommand) -> NavigateAccepted:
        """Send the navigator a command (a goal, or a goal to adopt); raises BusError."""
        return query_model(
            self._bus,
            keys.navigate(link.name),
            NavigateAccepted,
            encode(command),
            timeout=self._settings.navigate_timeout_s,
            service="navigator",
        )

    def _adopt(self, link: RobotLink, run: RequestRun) -> bool:
        """Ask a navigator to take over following the request's goal; whether one did."""
        goal = next((e.goal.goal for e in reversed(run.record().events) if e.goal), None)
        if goal is None or run.goal_id is None:
            return False
        command = NavigateCommand(request_id=run.request_id, goal=goal, adopt_goal_id=run.goal_id)
        try:
            accepted = self._command(link, command)
        except BusError as exc:
            log.info(
                "%s: no navigator adopted %s: %s", link.name, run.request_id, exc.error.message
            )
            return False
        if not accepted.accepted:
            reason = accepted.error.message if accepted.error else "refused"
            log.info("%s: the navigator did not adopt %s: %s", link.name, run.request_id, reason)
        return accepted.accepted

    def _follow(
        self,
        link: RobotLink,
        run: RequestRun,
        inbox: queue.SimpleQueue[NavMessage],
        goal_id: bytes | None,
    ) -> None:
        """Wait for the navigation's end: the navigator's result, or the robot's own status."""
        settings = self._settings
        clock = time.monotonic
        deadline = clock() + settings.navigation_timeout_s
        heard = clock()
        stalled = False
        recoveries = 0
        navigator_lost = False
        ended_at: float | None = None
        """When the robot said the goal ended: its navigator's result gets a short grace."""
        ended: GoalStatus | None = None
        while True:
            wakes = [deadline]
            if not stalled and not navigator_lost:
                wakes.append(heard + settings.stall_timeout_s)
            if ended_at is not None:
                wakes.append(ended_at + settings.result_grace_s)
            try:
                item: NavMessage | _Nothing = inbox.get(timeout=max(0.0, min(wakes) - clock()))
            except queue.Empty:
                item = _Nothing()
            now = clock()
            if item is None:
                if run.terminal:
                    return  # ended elsewhere (shutdown): nothing left to wait for
                if run.cancel_reason is not None:
                    self._stop(link, run, inbox, goal_id, why=run.cancel_reason)
                    return
            elif isinstance(item, NavProgress):
                heard = now
                if stalled:
                    stalled = False
                    run.notice("The robot is reporting again", progress=item)
                if item.number_of_recoveries > recoveries:
                    recoveries = item.number_of_recoveries
                    run.notice(
                        f"The robot is stuck and trying to free itself (recovery {recoveries})",
                        progress=item,
                    )
                else:
                    run.progress(item)
            elif isinstance(item, NavResult):
                self._arrived(link, run, item)
                return
            elif isinstance(item, RobotGoalStatus):
                heard = now
                if item.status is not None and item.status.terminal and ended_at is None:
                    ended, ended_at = item.status, now
            elif isinstance(item, NavigatorChange):
                if not item.alive and not self._bus.alive(keys.alive("navigator"), timeout=0.5):
                    if not navigator_lost:
                        navigator_lost = True
                        run.notice(
                            "Lost contact with the navigator; watching the robot's own status"
                        )
                elif item.alive and navigator_lost and self._adopt(link, run):
                    navigator_lost = False
                    heard = now
                    run.notice("A navigator took over following the robot")
            if (
                ended is not None
                and ended_at is not None
                and now >= ended_at + settings.result_grace_s
            ):
                self._arrived(link, run, self._result_from_status(run, ended))
                return
            if not stalled and not navigator_lost and now - heard >= settings.stall_timeout_s:
                stalled = True
                run.notice(
                    f"The robot has not reported for {settings.stall_timeout_s:g} s: it may be "
                    "stuck, or its link may be down"
                )
            if now >= deadline:
                self._timed_out(link, run, inbox, goal_id)
                return

    def _stop(
        self,
        link: RobotLink,
        run: RequestRun,
        inbox: queue.SimpleQueue[NavMessage],
        goal_id: bytes | None,
        *,
        why: str,
    ) -> None:
        """Stop the robot for a cancel; the request ends once the robot confirms it stopped."""
        outcome = self._halt(link, run, inbox, goal_id)
        if outcome is not None:
            run.finish_navigation(outcome)
            return
        run.fail(
            ErrorInfo(
                code=ErrorCode.STOP_UNCONFIRMED,
                message=f"Tried to stop the robot ({why}), but nothing confirmed that it "
                f"stopped within {self._settings.cancel_wait_s:g} s: it may still be moving",
            )
        )

    def _timed_out(
        self,
        link: RobotLink,
        run: RequestRun,
        inbox: queue.SimpleQueue[NavMessage],
        goal_id: bytes | None,
    ) -> None:
        limit = f"{self._settings.navigation_timeout_s:g} s"
        outcome = self._halt(link, run, inbox, goal_id)
        if outcome is not None and outcome.outcome is NavOutcome.SUCCEEDED:
            run.finish_navigation(outcome)
        elif outcome is not None:
            run.fail(
                ErrorInfo(
                    code=ErrorCode.TIMEOUT,
                    message=f"The robot did not arrive within {limit}; it was stopped",
                ),
                result=outcome,
            )
        else:
            run.fail(
                ErrorInfo(
                    code=ErrorCode.STOP_UNCONFIRMED,
                    message=f"The robot did not arrive within {limit}, and nothing confirmed "
                    "that it stopped: it may still be moving",
                )
            )

    def _halt(
        self,
        link: RobotLink,
        run: RequestRun,
        inbox: queue.SimpleQueue[NavMessage],
        goal_id: bytes | None,
    ) -> NavResult | None:
        """Cancel the goal and wait (bounded) until the robot says it ended; its result, or
        None when nothing confirmed that the robot stopped."""
        settings = self._settings
        if not self._cancel_navigation(link, run) and goal_id is not None:
            # The navigator is gone or does not know the goal: ask the robot itself.
            said = link.cancel_at_robot(goal_id, timeout=settings.nav_cancel_timeout_s)
            log.info("%s: direct cancel of %s: %s", link.name, run.request_id, said)
        deadline = time.monotonic() + settings.cancel_wait_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                item = inbox.get(timeout=remaining)
            except queue.Empty:
                break
            if item is None and run.terminal:
                return None  # ended elsewhere (shutdown): nobody waits for the answer
            if isinstance(item, NavResult):
                return item
            if (
                isinstance(item, RobotGoalStatus)
                and item.status is not None
                and item.status.terminal
            ):
                return self._result_from_status(run, item.status)
            if isinstance(item, NavProgress):
                run.progress(item)
        if goal_id is None:
            return None
        # Nothing came: ask the robot's action server for its status list once more.
        status = link.refresh_goal_status(goal_id, timeout=settings.nav_cancel_timeout_s)
        if status is not None and status.terminal:
            return self._result_from_status(run, status)
        return None

    @staticmethod
    def _result_from_status(run: RequestRun, status: GoalStatus) -> NavResult:
        """The result the robot's own status list gives a goal (it carries no error code)."""
        outcomes = {
            GoalStatus.SUCCEEDED: NavOutcome.SUCCEEDED,
            GoalStatus.CANCELED: NavOutcome.CANCELED,
        }
        return NavResult(
            request_id=run.request_id,
            outcome=outcomes.get(status, NavOutcome.ABORTED),
            error_msg=""
            if status is GoalStatus.SUCCEEDED
            else f"the robot's action server reports the goal {status.name}",
        )

    def _not_navigating(self, run: RequestRun, error: ErrorInfo) -> None:
        reason = run.cancel_reason
        if reason is not None and error.code is not ErrorCode.STOP_UNCONFIRMED:
            run.end_canceled(f"Canceled: {reason}")
        else:
            run.fail(error)

    def _cancel_navigation(self, link: RobotLink, run: RequestRun) -> bool:
        """Ask the navigator to cancel the request's goal; whether Nav2 took the cancel."""
        try:
            reply = query_model(
                self._bus,
                keys.nav_cancel(link.name, run.request_id),
                CancelReply,
                timeout=self._settings.nav_cancel_timeout_s,
                service="navigator",
            )
        except BusError as exc:
            log.warning(
                "%s: cancel of navigation %s failed: %s",
                link.name,
                run.request_id,
                exc.error.message,
            )
            return False
        log.info("%s: cancel of navigation %s: %s", link.name, run.request_id, reply.message)
        return reply.accepted


class _Nothing:
    """Nothing arrived before the follow loop's next deadline."""


@dataclass(frozen=True)
class _Target:
    """What a navigation goes to: the object to find in front of the robot on arrival."""

    label: str
    words: str
    """How the arrival check asks for it (the VLM's description of it, else its label)."""
    standoff_m: float


def _area(detection: Detection) -> float:
    box = detection.bbox
    return (box.x_max - box.x_min) * (box.y_max - box.y_min)


def _unchecked(label: str, why: str) -> ArrivalCheck:
    """The arrival check that could not look: say so, do not claim either way."""
    return ArrivalCheck(
        verified=False,
        reply=f"I arrived where I expected the {label}, but could not check that it is in "
        f"front of me: {why}",
    )
