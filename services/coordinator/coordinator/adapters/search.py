"""What is not in view: the object memory, then turning in place (Nav2's Spin, through the
navigator) to look around.

:class:`Spinner` turns the robot by an angle and waits (bounded) for the robot's word that the
turn ended. A cancel of the request while it turns asks the navigator to cancel the spin and
waits for the robot to confirm it: the request ends ``canceled`` only then, and ``failed`` /
``stop_unconfirmed`` when nothing confirms it.
"""

from __future__ import annotations

import logging
import math
import queue
import time
from collections.abc import Callable

from coordinator.adapters.memory import MemoryKeeper
from coordinator.adapters.navigation import (
    cancel_at_navigator,
    command_navigator,
    navigator_error,
)
from coordinator.adapters.robot import RobotLink
from coordinator.config import CoordinatorSettings
from coordinator.core.frames import Capture
from coordinator.core.lifecycle import RequestRun
from shared import keys
from shared.bus import Bus, BusError, Sample
from shared.messages import (
    ErrorCode,
    ErrorInfo,
    LocateResult,
    NavOutcome,
    NavResult,
    RememberedObject,
    SpinCommand,
    decode,
)

log = logging.getLogger(__name__)

RESULT_SLACK_S = 5.0
"""How much longer than a turn's time allowance its result is waited for."""


def search_turns(step_deg: float) -> tuple[int, float]:
    """Return how many turns make a full turn in steps of at most ``step_deg``, and each one's
    angle (rad)."""
    turns = max(2, math.ceil(360.0 / step_deg))
    return turns, 2 * math.pi / turns


class Stopped(Exception):
    """The request ended while turning (canceled, or the turn's stop not confirmed)."""


class Spinner:
    """Turns a robot in place for a request."""

    def __init__(self, bus: Bus, settings: CoordinatorSettings) -> None:
        self._bus = bus
        self._settings = settings

    def turn(self, link: RobotLink, run: RequestRun, angle: float) -> ErrorInfo | None:
        """Turn by ``angle`` (rad, + counter-clockwise); None once the robot says it did.

        Raises :class:`Stopped` when the request was canceled meanwhile (it has then ended).
        """
        inbox: queue.SimpleQueue[NavResult | None] = queue.SimpleQueue()
        key = keys.spin_result(link.name, run.request_id)

        def on_result(sample: Sample) -> None:
            try:
                inbox.put(decode(NavResult, sample.payload))
            except ValueError as exc:
                log.warning("%s: unreadable spin result: %s", link.name, exc)

        handle = self._bus.subscribe(key, on_result)
        run.set_turning(True)
        try:
            run.on_stop(lambda: inbox.put(None))
            command = SpinCommand(
                request_id=run.request_id,
                angle=angle,
                time_allowance_s=self._settings.spin_timeout_s,
            )
            try:
                accepted = command_navigator(
                    self._bus, self._settings, keys.spin(link.name), command
                )
            except BusError as exc:
                self._cancel(link, run)  # no answer does not mean no turn
                if not exc.timed_out:
                    # Nothing took it (no spin queryable: a navigator without Spin): not given.
                    return exc.error
                return navigator_error(self._bus, exc, what="the turn", motion="turning")
            if not accepted.accepted:
                return accepted.error or ErrorInfo(
                    code=ErrorCode.NAVIGATION_REJECTED, message="The navigator refused the turn"
                )
            return self._wait(link, run, inbox)
        finally:
            run.set_turning(False)
            handle.close()

    def _wait(
        self, link: RobotLink, run: RequestRun, inbox: queue.SimpleQueue[NavResult | None]
    ) -> ErrorInfo | None:
        deadline = time.monotonic() + self._settings.spin_timeout_s + RESULT_SLACK_S
        canceled = False
        while True:
            remaining = deadline - time.monotonic()
            try:
                result = inbox.get(timeout=max(0.0, remaining)) if remaining > 0 else None
            except queue.Empty:
                result = None
            if result is None and run.cancel_reason is not None and not canceled:
                canceled = True
                self._cancel(link, run)
                deadline = time.monotonic() + self._settings.nav_cancel_timeout_s
                continue
            if result is None and time.monotonic() < deadline:
                continue  # woken by the request's end or a stray wake: wait on
            if result is None:
                self._end_unconfirmed(link, run, canceled)
                raise Stopped
            if canceled or run.cancel_reason is not None:
                if result.outcome is NavOutcome.TIMEOUT:  # the navigator's word, not the robot's
                    self._end_unconfirmed(link, run, canceled=True)
                else:  # the turn ended on the robot, however: it stands still
                    run.end_canceled(f"Canceled: {run.cancel_reason}", result=result)
                raise Stopped
            if result.outcome is NavOutcome.SUCCEEDED:
                return None
            return ErrorInfo(
                code=ErrorCode.NAVIGATION_FAILED,
                message=f"The robot could not turn: {result.error_msg}",
            )

    def _end_unconfirmed(self, link: RobotLink, run: RequestRun, canceled: bool) -> None:
        if not canceled:
            self._cancel(link, run)
        run.fail(
            ErrorInfo(
                code=ErrorCode.STOP_UNCONFIRMED,
                message="The robot did not say that its turn ended: it may still be turning",
            )
        )

    def _cancel(self, link: RobotLink, run: RequestRun) -> None:
        """Ask the navigator to cancel the turn (the robot's word on it is awaited elsewhere)."""
        key = keys.spin_cancel(link.name, run.request_id)
        cancel_at_navigator(self._bus, self._settings, link, run, key, "turn")


Ask = Callable[[Capture], LocateResult | None]
"""Ask the VLM for the request's target in a capture (None: the request has ended)."""
Recapture = Callable[[], Capture | None]
"""Take a capture newer than now (None: the request has ended)."""


class NotInView:
    """What a request does when the VLM does not see its target: memory first, then a look
    around in ``search_turns`` turns; after a full turn it says what it saw instead."""

    def __init__(self, bus: Bus, settings: CoordinatorSettings, memory: MemoryKeeper) -> None:
        self.spinner = Spinner(bus, settings)
        self._settings = settings
        self._memory = memory

    def find(
        self,
        link: RobotLink,
        run: RequestRun,
        view: Capture,
        located: LocateResult,
        ask: Ask,
        recapture: Recapture,
    ) -> tuple[Capture, LocateResult] | RememberedObject | None:
        """Return the capture and answer that show the target, the remembered object the
        request means, or None once the request has ended (not found, failed, canceled)."""
        if located.target:
            self._memory.contradict(link, view, located.target)
        remembered = self._memory.recall(link, run.request_id, run.text, located.target)
        if remembered is not None:
            return remembered
        what = f"a {located.target}" if located.target else "what you asked for"
        seen = self._seen(link, run, view)
        turns, angle = search_turns(self._settings.search_step_deg)
        for turn in range(1, turns + 1):
            if not run.notice(f"I cannot see {what} from here; turning to look ({turn}/{turns})"):
                return None
            try:
                error = self.spinner.turn(link, run, angle)
            except Stopped:
                return None
            if error is not None and error.code is ErrorCode.STOP_UNCONFIRMED:
                run.fail(error, reply=located.reply)  # the robot may be turning: say so
                return None
            if error is not None:
                # Not a failure of the request's own: what was not in view still is not.
                said = located.reply.strip() or f"I cannot see {what}."
                run.fail(
                    ErrorInfo(
                        code=ErrorCode.TARGET_NOT_FOUND,
                        message=f"{said} I could not turn to look around: {error.message}",
                    ),
                    reply=located.reply,
                )
                return None
            if turn == turns:
                break  # facing where it started: that view was seen first
            view_now = recapture()
            if view_now is None:
                return None
            again = ask(view_now)
            if again is None:
                return None
            if again.found and again.detections:
                return view_now, again
            if again.target:
                self._memory.contradict(link, view_now, again.target)
            seen += [label for label in self._seen(link, run, view_now) if label not in seen]
        saw = f"I could see {_listing(seen)}." if seen else "I saw nothing I can name."
        message = f"I turned all the way round and found no {what.removeprefix('a ')}. {saw}"
        run.fail(ErrorInfo(code=ErrorCode.TARGET_NOT_FOUND, message=message), reply=message)
        return None

    def _seen(self, link: RobotLink, run: RequestRun, view: Capture) -> list[str]:
        """Describe ``view`` (and remember what it shows); the labels, or none on an error."""
        try:
            scene = self._memory.observe(link, view, run.request_id)
        except BusError as exc:
            log.warning("%s: no description of the view: %s", link.name, exc.error.message)
            return []
        return list(dict.fromkeys(o.label for o in scene.objects))


def _listing(labels: list[str]) -> str:
    named = [f"a {label}" for label in labels]
    return named[0] if len(named) == 1 else f"{', '.join(named[:-1])} and {named[-1]}"
