"""What the simulator knows about each frame it published, for the simulated VLM server.

The renderer records every published frame here with the objects visible in it; the VLM server
finds the frame an incoming image came from (the image may have been re-encoded lossily, e.g.
JPEG) and answers from that frame's ground truth.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from shared.messages import BBox

THUMB_SHAPE = (60, 80)


@dataclass(frozen=True)
class VisibleObject:
    """One object instance seen in a frame: its tight box from the segmentation."""

    label: str
    instance_id: int
    bbox: BBox
    pixel_count: int
    distance_m: float
    """Exact median depth: the simulator's truth, which the RGB image sent to a VLM lacks."""
    colours: tuple[str, ...] = ()
    """Names of the colours most of its pixels show, most first (``sim_robot.core.colours``)."""


@dataclass(frozen=True)
class GroundTruthFrame:
    """A published frame: stamp, size, a small grey thumbnail for matching, visible objects."""

    stamp: float
    width: int
    height: int
    thumbnail: np.ndarray
    visible: tuple[VisibleObject, ...]


def thumbnail(rgb: np.ndarray) -> np.ndarray:
    """Reduce an H×W×3 uint8 image to a THUMB_SHAPE grey float32 thumbnail by block means."""
    th, tw = THUMB_SHAPE
    h, w = rgb.shape[:2]
    if h % th == 0 and w % tw == 0:
        # Equal blocks (640×480 and its multiples): integer sums, 14× faster than the float
        # path below, which a camera tick paid on every frame.
        by, bx = h // th, w // tw
        rows = rgb.reshape(th, by, w * 3).sum(axis=1, dtype=np.uint32)
        sums = rows.reshape(th, tw, bx * 3).sum(axis=2)
        means: np.ndarray = (sums / np.float32(by * bx * 3)).astype(np.float32)
        return means
    grey = rgb.astype(np.float32).mean(axis=2)
    ys = (np.arange(th + 1) * h) // th
    xs = (np.arange(tw + 1) * w) // tw
    rows_f = np.add.reduceat(grey, ys[:-1], axis=0) / np.diff(ys)[:, None]
    thumb: np.ndarray = (np.add.reduceat(rows_f, xs[:-1], axis=1) / np.diff(xs)[None, :]).astype(
        np.float32
    )
    return thumb


class FrameHistory:
    """A bounded, thread-safe ring of recently published frames."""

    def __init__(self, size: int = 64, max_mean_abs_diff: float = 10.0) -> None:
        self._frames: deque[GroundTruthFrame] = deque(maxlen=size)
        self._lock = threading.Lock()
        self.max_mean_abs_diff = max_mean_abs_diff

    def add(self, frame: GroundTruthFrame) -> None:
        """Record a published frame."""
        with self._lock:
            self._frames.append(frame)

    def latest(self) -> GroundTruthFrame | None:
        """Return the most recent frame, if any."""
        with self._lock:
            return self._frames[-1] if self._frames else None

    def match(self, rgb: np.ndarray) -> GroundTruthFrame | None:
        """Return the recorded frame ``rgb`` was taken from (newest best match), or None."""
        thumb = thumbnail(rgb)
        with self._lock:
            frames = list(self._frames)
        best: GroundTruthFrame | None = None
        best_diff = self.max_mean_abs_diff
        for frame in reversed(frames):
            diff = float(np.abs(frame.thumbnail - thumb).mean())
            if diff < best_diff:
                best, best_diff = frame, diff
        return best
