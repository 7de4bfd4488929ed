"""What the chat page shows: its welcome sentence, and of a robot its camera frame as a small
JPEG, its map, its path.

Pure: decoded ROS messages and numpy arrays in, bytes and models out. The adapter
(``adapters/robot_view.py``) keeps the latest samples and calls these on demand.
"""

from __future__ import annotations

import html
import math
import struct
import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import simplejpeg
from pydantic import Field

from shared.messages import Model, Pose2D
from shared.ros.convert import quaternion_to_yaw
from shared.ros.images import image_to_array

MAX_PATH_POINTS = 200
"""A path is thinned to at most this many points for the page (a cell-by-cell plan has
thousands; a drawing needs a few per metre)."""


EXAMPLES_MARKER = "<!-- examples -->"
"""Where the chat page's welcome sentence takes its example requests."""


def welcome_page(page: str, examples: Sequence[str]) -> str:
    """Return the chat page with ``examples`` suggested in its welcome sentence (escaped)."""
    quoted_examples = [f"<q>{html.escape(e)}</q>" for e in examples]
    if not quoted_examples:
        return page
    listed = ", ".join(quoted_examples[:-1])
    listed = f"{listed} or {quoted_examples[-1]}" if listed else quoted_examples[-1]
    return page.replace(EXAMPLES_MARKER, f", for example {listed}", 1)


class MapView(Model):
    """A robot's occupancy grid as the page draws it: geometry, and where its picture is."""

    robot: str
    frame_id: str
    resolution: float = Field(gt=0.0, description="Metres per cell.")
    width: int = Field(gt=0, description="Cells along x.")
    height: int = Field(gt=0, description="Cells along y.")
    origin: Pose2D = Field(description="The map pose of cell (0, 0)'s outer corner.")
    version: str = Field(description="Changes whenever the grid does.")
    extent: tuple[float, float, float, float] = Field(
        description="Where the map has something (x_min, y_min, x_max, y_max in the grid's "
        "own axes, metres from its origin): its occupied cells and a margin, else the whole grid."
    )
    image: str = Field(description="The grid as a PNG (north up: row 0 is the largest y).")


class PathView(Model):
    """A planned path (Nav2's ``plan``), thinned for drawing."""

    frame_id: str
    age_s: float = Field(ge=0.0, description="Seconds since the gateway received it.")
    points: list[tuple[float, float]]


class OtherRobot(Model):
    """Another robot on the same map."""

    robot: str
    pose: Pose2D


class SceneObject(Model):
    """An object the robots remember, drawn on the map."""

    label: str
    x: float
    y: float
    description: str | None = None


class SceneView(Model):
    """What moves on a robot's map: its pose, the other robots, its path, remembered objects."""

    robot: str
    pose: Pose2D | None = Field(description="None when no coordinator knows where it is.")
    others: list[OtherRobot] = Field(default_factory=list)
    plan: PathView | None = Field(
        default=None, description="The latest global path, None when none came recently."
    )
    objects: list[SceneObject] = Field(default_factory=list)


# ---------------------------------------------------------------- camera


def downscale(pixels: npt.NDArray[np.uint8], max_width: int) -> npt.NDArray[np.uint8]:
    """Shrink an H×W×3 image by a whole factor to at most ``max_width`` wide (box filter)."""
    height, width = pixels.shape[:2]
    factor = math.ceil(width / max_width)
    if factor <= 1:
        return pixels
    h, w = height // factor, width // factor
    blocks = pixels[: h * factor, : w * factor].reshape(h, factor, w, factor, -1)
    return np.asarray(blocks.mean(axis=(1, 3), dtype=np.float32).round(), dtype=np.uint8)


def camera_jpeg(pixels: npt.NDArray[np.uint8], max_width: int, quality: int) -> bytes:
    """Encode an RGB frame as a JPEG at most ``max_width`` pixels wide."""
    small = np.ascontiguousarray(downscale(pixels, max_width))
    return bytes(
        simplejpeg.encode_jpeg(small, quality=quality, colorspace="RGB", colorsubsampling="420")
    )


def colour_pixels(message: Any, compressed: bool) -> npt.NDArray[np.uint8]:
    """Return a decoded Image's (or CompressedImage's) pixels as H×W×3 RGB (ValueError if not)."""
    if not compressed:
        return np.asarray(image_to_array(message), dtype=np.uint8)
    data = bytes(message.data)
    try:
        return np.asarray(simplejpeg.decode_jpeg(data, colorspace="RGB"), dtype=np.uint8)
    except ValueError as exc:  # a PNG, or no image at all
        raise ValueError(f"the compressed colour image is no JPEG: {exc}") from exc


# ---------------------------------------------------------------- map


def grid_cells(message: Any) -> npt.NDArray[np.int8]:
    """Return a decoded OccupancyGrid's cells as a height×width array (ValueError if malformed)."""
    info = message.info
    width, height = int(info.width), int(info.height)
    data = np.asarray(message.data, dtype=np.int8)
    if width <= 0 or height <= 0 or data.size != width * height or info.resolution <= 0:
        raise ValueError(f"map data has {data.size} cells for a {width}x{height} grid")
    return data.reshape(height, width)


EXTENT_MARGIN_M = 0.5


def occupied_extent(
    cells: npt.NDArray[np.int8], resolution: float
) -> tuple[float, float, float, float]:
    """Return the box round the occupied cells plus a margin, inside the grid (metres)."""
    height, width = cells.shape
    rows, cols = np.nonzero(cells >= OCCUPIED_FROM)
    if rows.size == 0:
        return (0.0, 0.0, width * resolution, height * resolution)
    margin = EXTENT_MARGIN_M
    return (
        max(0.0, float(cols.min()) * resolution - margin),
        max(0.0, float(rows.min()) * resolution - margin),
        min(width * resolution, float(cols.max() + 1) * resolution + margin),
        min(height * resolution, float(rows.max() + 1) * resolution + margin),
    )


def map_view(
    robot: str, message: Any, cells: npt.NDArray[np.int8], version: str, image: str
) -> MapView:
    """Describe a decoded OccupancyGrid for the page."""
    info = message.info
    position = info.origin.position
    return MapView(
        robot=robot,
        frame_id=str(message.header.frame_id).lstrip("/"),
        resolution=float(info.resolution),
        width=int(info.width),
        height=int(info.height),
        origin=Pose2D(
            frame_id=str(message.header.frame_id).lstrip("/"),
            x=float(position.x),
            y=float(position.y),
            yaw=quaternion_to_yaw(info.origin.orientation),
        ),
        version=version,
        extent=occupied_extent(cells, float(info.resolution)),
        image=image,
    )


OCCUPIED_FROM = 65
"""Occupancy from which a cell counts as occupied (map_server's default occupied_thresh)."""

# Occupancy (0–100, -1 unknown) to grey: free light, occupied dark, unknown in between.
_FREE, _UNKNOWN, _OCCUPIED = 246, 205, 60


def grid_png(cells: npt.NDArray[np.int8]) -> bytes:
    """Draw occupancy cells as a greyscale PNG, north up (row 0 is the grid's last row)."""
    grey = np.full(cells.shape, _UNKNOWN, dtype=np.uint8)
    known = cells >= 0
    share = np.clip(cells, 0, 100).astype(np.float32) / 100.0
    grey[known] = np.round(_FREE + (_OCCUPIED - _FREE) * share[known]).astype(np.uint8)
    return png_grey(grey[::-1])


def png_grey(pixels: npt.NDArray[np.uint8]) -> bytes:
    """Encode an 8-bit greyscale image as PNG (filter 0 on every row)."""
    height, width = pixels.shape

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    rows = np.hstack([np.zeros((height, 1), dtype=np.uint8), np.ascontiguousarray(pixels)])
    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"".join(
        [
            b"\x89PNG\r\n\x1a\n",
            chunk(b"IHDR", header),
            chunk(b"IDAT", zlib.compress(rows.tobytes(), 6)),
            chunk(b"IEND", b""),
        ]
    )


# ---------------------------------------------------------------- path


def thin_path(
    points: list[tuple[float, float]], limit: int = MAX_PATH_POINTS
) -> list[tuple[float, float]]:
    """Keep at most ``limit`` points of a path, evenly spread, its first and last kept."""
    if len(points) <= limit:
        return points
    step = (len(points) - 1) / (limit - 1)
    return [points[round(i * step)] for i in range(limit)]
