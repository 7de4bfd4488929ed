"""Simulated time: ``speed`` times faster than the wall clock, from a chosen epoch.

Every stamp the simulator publishes (images, camera_info, TF, map, feedback, status, goal
stamps) is read from one :class:`SimClock` per process, so they all agree. It runs on the
monotonic clock, so wall-clock adjustments never make simulated time jump.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class SimClock:
    """Simulated seconds since the Unix epoch, advancing ``speed`` times faster than real time."""

    def __init__(
        self,
        speed: float = 1.0,
        epoch: float | None = None,
        *,
        monotonic: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        if not speed > 0.0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.speed = speed
        self.epoch = wall() if epoch is None else epoch
        """Simulated time at start-up (default: the wall-clock time then)."""
        self._monotonic = monotonic
        self._start = monotonic()

    def now(self) -> float:
        """Return the current simulated time (s)."""
        return self.epoch + (self._monotonic() - self._start) * self.speed
