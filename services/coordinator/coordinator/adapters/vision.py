"""Looking through a robot's camera and asking the vlm about the view."""

from __future__ import annotations

from coordinator.adapters.robot import RobotLink
from coordinator.config import CoordinatorSettings
from coordinator.core.frames import Capture, capture
from coordinator.core.lifecycle import RequestRun
from shared import keys
from shared.bus import Bus, BusError, Cancellation, query_model
from shared.messages import (
    DescribeQuery,
    ErrorCode,
    ErrorInfo,
    LocateQuery,
    M,
    encode,
)


class Vision:
    """A robot's newest view, and the vlm's answers about it."""

    def __init__(self, bus: Bus, settings: CoordinatorSettings) -> None:
        self._bus = bus
        self._settings = settings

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
