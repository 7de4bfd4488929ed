"""The look on arrival: once a navigation succeeded, is its target in front of the robot?

A new frame, ``vlm/locate`` of the target's words, grounding's depth of the instance the VLM
selects (else the most central one); what the VLM sees instead when the target is not there.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass

from coordinator.adapters.grounding import ground
from coordinator.adapters.robot import RobotLink
from coordinator.adapters.vision import Vision
from coordinator.config import CoordinatorSettings
from coordinator.core.dialogue import (
    ArrivalView,
    in_front,
    missed_arrival,
    most_central,
    unchecked_arrival,
)
from coordinator.core.frames import Capture, CaptureError
from coordinator.core.lifecycle import RequestRun
from shared import keys
from shared.bus import Bus, BusError
from shared.messages import (
    ArrivalCheck,
    DescribeQuery,
    LocateQuery,
    LocateResult,
    NavOutcome,
    NavResult,
    SceneDescription,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Target:
    """What a navigation goes to: the object to find in front of the robot on arrival."""

    label: str
    words: str
    """How the arrival check asks for it (the VLM's description of it, else its label)."""
    standoff_m: float


class Arrivals:
    """Ends navigations: on success, with the check of what is in front of the robot."""

    def __init__(self, bus: Bus, settings: CoordinatorSettings, vision: Vision) -> None:
        self._bus = bus
        self._settings = settings
        self._vision = vision
        self._targets: dict[str, Target] = {}
        """Navigating requests -> what to look for on arrival."""

    @contextmanager
    def expecting(self, run: RequestRun, target: Target) -> Iterator[None]:
        """Look for ``target`` when ``run``'s navigation, inside the block, succeeds."""
        self._targets[run.request_id] = target
        try:
            yield
        finally:
            self._targets.pop(run.request_id, None)

    def arrived(self, link: RobotLink, run: RequestRun, result: NavResult) -> None:
        """End a navigation that ended: on success, look whether the target is in front."""
        target = self._targets.get(run.request_id)
        if (
            result.outcome is not NavOutcome.SUCCEEDED
            or target is None
            or not self._settings.arrival_check
        ):
            run.finish_navigation(result)
            return
        run.finish_navigation(result, arrival=self._check(link, run, target))

    def _check(self, link: RobotLink, run: RequestRun, target: Target) -> ArrivalCheck:
        """Take a new frame, find the target in it, and judge whether it is in front."""
        vision, label = self._vision, target.label
        try:
            view = vision.look(link, after=time.monotonic())
            query = LocateQuery(
                request_id=run.request_id,
                text=f"the {target.words}",
                compressed=link.config.color_compressed,
            )
            located = vision.ask_vlm(link, None, keys.vlm_locate(), LocateResult, view, query)
        except CaptureError as exc:
            return unchecked_arrival(label, exc.error.message)
        except BusError as exc:
            return unchecked_arrival(label, vision.vlm_error(exc).message)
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
                    estimate = ground(
                        self._bus, self._settings, link, view, detection, run.request_id
                    )
                    depth = estimate.depth_m
                seen = ArrivalView(detection, depth)
        limit = target.standoff_m + self._settings.arrival_tolerance_m
        if seen is not None and in_front(seen, width, limit):
            return ArrivalCheck(
                verified=True, reply=f"I'm at the {label}.", detection=seen.detection
            )
        return missed_arrival(label, seen, self._describe(link, run, view))

    def _describe(self, link: RobotLink, run: RequestRun, view: Capture) -> str:
        """What the VLM sees in ``view``, for the user; empty when it cannot say."""
        query = DescribeQuery(request_id=run.request_id, compressed=link.config.color_compressed)
        try:
            scene = self._vision.ask_vlm(
                link, None, keys.vlm_describe(), SceneDescription, view, query
            )
        except BusError as exc:
            log.info("%s: no description of the arrival view: %s", link.name, exc.error.message)
            return ""
        return scene.reply.strip() if scene is not None else ""
