"""The simulated robots heard of on the bus, shared by every robot node of a process."""

from __future__ import annotations

import logging
import threading
import time

from pydantic import ValidationError

from shared import keys
from shared.bus import Bus, Closeable, Sample
from shared.messages import SimRobotState, decode

log = logging.getLogger(__name__)


OTHERS_TTL_S = 2.0
"""A robot whose state has not been heard of for this long (wall s) is gone."""


class Roster:
    """The simulated robots heard of on ``keys.sim_robot_state()``, for every node of a process.

    One subscription per process: with one per node, ten robots' states at 20 Hz were each
    received and decoded ten times (2000 a second).
    """

    def __init__(self) -> None:
        self._states: dict[str, tuple[SimRobotState, float]] = {}
        self._lock = threading.Lock()

    def listen(self, bus: Bus) -> Closeable:
        """Subscribe to every robot's state on ``bus``; close the handle to stop."""
        return bus.subscribe(keys.sim_robot_state(), self._on_state)

    def others(self, robot: str) -> list[SimRobotState]:
        """Return the robots but ``robot`` heard of recently."""
        now = time.monotonic()
        with self._lock:
            for name in [n for n, (_, seen) in self._states.items() if now - seen > OTHERS_TTL_S]:
                del self._states[name]
            return [state for name, (state, _) in self._states.items() if name != robot]

    def _on_state(self, sample: Sample) -> None:
        try:
            state = decode(SimRobotState, sample.payload)
        except ValidationError as exc:
            log.warning("bad robot state on %s: %s", sample.key, exc)
            return
        with self._lock:
            self._states[state.robot] = (state, time.monotonic())
