"""The simulated model's seeded imperfection: missed targets and jittered boxes."""

from __future__ import annotations

import threading

import numpy as np

from sim_robot.vlm_server.settings import VlmServerSettings


class Imperfection:
    """The seeded randomness of the simulated model: missed targets and jittered boxes."""

    def __init__(self, settings: VlmServerSettings) -> None:
        self._jitter_px = settings.box_jitter_px
        self._miss_rate = settings.miss_rate
        self._rng = np.random.default_rng(settings.seed)
        # A numpy Generator is not thread-safe; the endpoint runs in a thread pool.
        self._lock = threading.Lock()

    def missed(self) -> bool:
        """Draw whether this answer misses a visible target."""
        if self._miss_rate <= 0.0:
            return False
        with self._lock:
            return bool(self._rng.random() < self._miss_rate)

    def offsets(self) -> tuple[float, float, float, float]:
        """Draw the noise of one box's four edges, in source pixels."""
        if self._jitter_px <= 0.0:
            return (0.0, 0.0, 0.0, 0.0)
        with self._lock:
            a, b, c, d = (float(v) for v in self._rng.normal(0.0, self._jitter_px, 4))
        return (a, b, c, d)


def box_in_image(
    box: tuple[float, float, float, float], width: int, height: int
) -> tuple[float, float, float, float]:
    """Order, clamp and widen a (jittered) box so it stays a real box of at least 1 pixel."""
    x1, x2 = sorted((min(max(box[0], 0.0), width), min(max(box[2], 0.0), width)))
    y1, y2 = sorted((min(max(box[1], 0.0), height), min(max(box[3], 0.0), height)))
    if x2 - x1 < 1.0:
        x1 = min(x1, width - 1.0)
        x2 = x1 + 1.0
    if y2 - y1 < 1.0:
        y1 = min(y1, height - 1.0)
        y2 = y1 + 1.0
    return (x1, y1, x2, y2)
