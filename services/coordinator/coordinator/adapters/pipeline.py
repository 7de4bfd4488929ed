"""A request's pipeline over the bus: capture, locate (vlm), ground (grounding), navigate.

Runs on its own worker thread per request. Every way out of :meth:`RequestPipeline.run` leaves
the request in a terminal stage: each step's failure ends it ``failed`` with the step's error,
a cancel ends it ``canceled``, and an unexpected exception ends it ``failed`` / ``internal``.
"""

from __future__ import annotations

import logging
import queue
import time

from coordinator.adapters.robot import NavMessage, RobotLink
from coordinator.config import CoordinatorSettings
from coordinator.core.frames import CaptureError, capture, depth_for_box
from coordinator.core.lifecycle import RequestRun, choose_detection
from shared import keys
from shared.bus import Bus, BusError, query_model
from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
    GoalEstimate,
    GoalQuery,
    LocateQuery,
    LocateResult,
    NavigateAccepted,
    NavigateCommand,
    NavProgress,
    RequestStage,
    encode,
)

log = logging.getLogger(__name__)


class RequestPipeline:
    """Drives requests through the other langnav services."""

    def __init__(self, bus: Bus, settings: CoordinatorSettings) -> None:
        self._bus = bus
        self._settings = settings

    def run(self, link: RobotLink, run: RequestRun) -> None:
        """Take ``run`` from ``accepted`` to a terminal stage."""
        try:
            self._run(link, run)
        except Exception:
            log.exception("%s: request %s failed unexpectedly", link.name, run.request_id)
            if run.stage is RequestStage.NAVIGATING:
                self._cancel_navigation(link, run)
            run.fail(
                ErrorInfo(code=ErrorCode.INTERNAL, message="The coordinator hit an internal error")
            )

    def _run(self, link: RobotLink, run: RequestRun) -> None:
        settings = self._settings
        if not run.advance(RequestStage.CAPTURING, "Looking through the robot's camera"):
            return
        try:
            view = capture(
                link.frames,
                link.tf,
                map_frame=link.config.map_frame,
                max_age_s=settings.frame_max_age_s,
                wait_s=settings.frame_wait_s,
                base_frame=link.config.base_frame,
            )
        except CaptureError as exc:
            run.fail(exc.error)
            return

        if not run.advance(RequestStage.LOCATING, "Asking the vision model what you mean"):
            return
        try:
            located = query_model(
                self._bus,
                keys.vlm_locate(),
                LocateResult,
                view.pair.color.cdr,
                attachment=encode(
                    LocateQuery(
                        request_id=run.request_id,
                        text=run.text,
                        compressed=link.config.color_compressed,
                    )
                ),
                timeout=settings.vlm_timeout_s,
                service="vlm",
            )
        except BusError as exc:
            run.fail(exc.error)
            return
        if not located.found or not located.detections:
            run.fail(
                ErrorInfo(
                    code=ErrorCode.TARGET_NOT_FOUND,
                    # The VLM's own sentence says best what it did not find.
                    message=located.reply.strip() or "Nothing in view matches the request",
                ),
                reply=located.reply,
            )
            return
        detection = choose_detection(located.detections)
        if not run.advance(
            RequestStage.GROUNDING,
            f"Found the {detection.label}; working out where it is",
            reply=located.reply,
            detection=detection,
        ):
            return

        try:
            depth, offset = depth_for_box(view.pair.depth, detection.bbox, settings.depth_margin_px)
        except ValueError as exc:
            run.fail(
                ErrorInfo(
                    code=ErrorCode.INVALID_DEPTH,
                    message=f"The robot's depth image is unusable: {exc}",
                )
            )
            return
        if view.base_in_map is None:
            log.warning(
                "%s: no %s in %s at the image stamp; grounding measures from the camera",
                link.name,
                link.config.base_frame,
                link.config.map_frame,
            )
        try:
            estimate = query_model(
                self._bus,
                keys.grounding_goal(),
                GoalEstimate,
                depth,
                attachment=encode(
                    GoalQuery(
                        request_id=run.request_id,
                        label=detection.label,
                        bbox=detection.bbox,
                        intrinsics=view.intrinsics,
                        camera_to_map=view.camera_to_map,
                        method=settings.grounding_method,
                        robot=link.name,
                        robot_position=view.base_in_map,
                        depth_offset=offset,
                    )
                ),
                timeout=settings.grounding_timeout_s,
                service="grounding",
            )
        except BusError as exc:
            run.fail(exc.error)
            return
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
        self._navigate(link, run, estimate)

    # ------------------------------------------------------------ navigation

    def _navigate(self, link: RobotLink, run: RequestRun, estimate: GoalEstimate) -> None:
        # Open the inbox before sending: the navigator may publish as soon as Nav2 accepts.
        with link.nav.inbox(run.request_id) as inbox:
            run.on_stop(lambda: inbox.put(None))
            command = NavigateCommand(request_id=run.request_id, goal=estimate.goal)
            try:
                accepted = query_model(
                    self._bus,
                    keys.navigate(link.name),
                    NavigateAccepted,
                    encode(command),
                    timeout=self._settings.navigate_timeout_s,
                    service="navigator",
                )
            except BusError as exc:
                if exc.error.code is ErrorCode.SERVICE_UNAVAILABLE:
                    # No answer does not mean no goal: make sure the robot does not drive off.
                    self._cancel_navigation(link, run)
                self._not_navigating(run, exc.error)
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
            self._follow(link, run, inbox)

    def _follow(
        self, link: RobotLink, run: RequestRun, inbox: queue.SimpleQueue[NavMessage]
    ) -> None:
        settings = self._settings
        deadline = time.monotonic() + settings.navigation_timeout_s
        canceling = False
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                item = inbox.get(timeout=remaining)
            except queue.Empty:
                continue
            if item is None:
                if run.terminal:
                    return  # ended elsewhere (shutdown): nothing left to wait for
                if not canceling:
                    canceling = True
                    self._cancel_navigation(link, run)
                    deadline = time.monotonic() + settings.cancel_wait_s
            elif isinstance(item, NavProgress):
                run.progress(item)
            else:
                run.finish_navigation(item)
                return
        if canceling:
            run.end_canceled(
                f"Canceled: {run.cancel_reason}; the navigator did not confirm within "
                f"{settings.cancel_wait_s:g} s"
            )
            return
        self._cancel_navigation(link, run)
        run.fail(
            ErrorInfo(
                code=ErrorCode.TIMEOUT,
                message=f"The robot did not arrive within {settings.navigation_timeout_s:g} s",
            )
        )

    def _not_navigating(self, run: RequestRun, error: ErrorInfo) -> None:
        reason = run.cancel_reason
        if reason is not None:
            run.end_canceled(f"Canceled: {reason}")
        else:
            run.fail(error)

    def _cancel_navigation(self, link: RobotLink, run: RequestRun) -> None:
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
            return
        log.info("%s: cancel of navigation %s: %s", link.name, run.request_id, reply.message)
