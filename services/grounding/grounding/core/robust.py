"""langnav's own estimator (``GroundingMethod.ROBUST``): foreground depth, metric standoff, yaw.

1. Pixels: the box shrunk by ``box_shrink`` of its width and height on each side, clipped to
   the image. Box coordinates are pixel *edges* (pixel ``c`` spans [c, c + 1), the convention
   of the VLM boxes and the simulator's ground truth), so every column whose span meets
   [x_min, x_max) is in; a box of less than one pixel still covers the pixel it lies in. Large
   boxes are sampled on a regular grid to at most ``max_depth_samples`` pixels.
2. The sampled pixels are grouped in ``depth_block``×``depth_block`` tiles and each tile with
   at least half its pixels valid (finite and > 0) gives one sample: the mean of its valid
   depths at the mean of their pixel positions. Stereo depth noise is independent from pixel
   to pixel while surfaces are not, so a 3×3 tile has a third of a pixel's noise: at 18 m
   (σ ≈ 1.6 m per pixel) that is what keeps a shelter and the building 4 m behind it apart.
3. The tile depths are histogrammed in log-depth, bins ``depth_bin`` wide, so a bin spans the
   same *relative* depth range near and far (stereo noise grows with depth). A bin is dense
   when its [1, 2, 1]-smoothed count holds ``dense_bin_share`` of the samples; a cluster is a
   run of dense bins. The foreground is the nearest cluster holding ``min_cluster_share`` of
   the samples — not the single nearest pixel, which noise, flying pixels at edges and small
   clutter own. If no cluster holds that share the largest one is taken; if no bin is dense
   (depths spread over a huge range) all valid samples are.
4. Target: the median depth z of the cluster's samples, on the ray through the median of their
   normalised image coordinates ((u − cx)/fx, (v − cy)/fy) — the cluster's back-projected
   centre, robust to the cluster's own outliers — mapped into the map by T_map←camera.
5. Goal: on the floor-plane line from the robot (its base, ``robot_position``, or else the
   camera origin projected on the floor) to the target, δ short of the target: a metric
   standoff wherever the target is in the image.
   The goal faces the target (yaw along that line).
6. With a map (:class:`~grounding.core.freespace.FreeSpace`), a goal in occupied, inflated or
   unreachable space moves to the nearest free cell reachable from the robot, and turns to face
   the target again from there; ``snapped_m`` reports how far it moved.

A target within δ of the robot (on the floor plane) is reached already: the goal is where the
robot stands, facing the target (``reached``), so the robot only turns. That needs the query's
``robot_position``; without it, and always for ``paper``, such a target is an error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from grounding.core.common import (
    DepthImage,
    GroundingError,
    GroundingParameters,
    check_inputs,
    query_standoff,
    require_finite,
    to_map,
)
from grounding.core.freespace import FreeSpace
from shared.messages import (
    BBox,
    ErrorCode,
    GoalEstimate,
    GoalQuery,
    GroundingMethod,
    NavGoal,
    Point3,
)

FloatArray = npt.NDArray[np.float64]

MIN_FACING_M = 1e-9
"""Closer than this on the floor (the target right below the robot), there is no direction to
the target: the goal keeps the camera's heading instead."""


@dataclass(frozen=True)
class BoxPixels:
    """The image rows and columns a box covers (half-open, clipped) and the sampling stride."""

    row0: int
    row1: int
    col0: int
    col1: int
    stride: int


@dataclass(frozen=True)
class Foreground:
    """The chosen depth cluster: its tiles' pixel coordinates and mean depths, and its share.

    ``share`` is the cluster's share of the box's valid tiles; ``valid`` the box's valid pixels.
    """

    cols: FloatArray
    rows: FloatArray
    depths: FloatArray
    share: float
    valid: int


def box_pixels(bbox: BBox, width: int, height: int, shrink: float, max_samples: int) -> BoxPixels:
    """Return the pixels of the shrunk box inside the image (GroundingError if there are none)."""
    dx = shrink * (bbox.x_max - bbox.x_min)
    dy = shrink * (bbox.y_max - bbox.y_min)
    x0, x1 = bbox.x_min + dx, bbox.x_max - dx
    y0, y1 = bbox.y_min + dy, bbox.y_max - dy
    # Pixel c spans [c, c + 1): it is in when that span meets [x0, x1); at least the one at x0.
    col0, row0 = math.floor(x0), math.floor(y0)
    col1, row1 = max(math.ceil(x1), col0 + 1), max(math.ceil(y1), row0 + 1)
    col0, col1 = max(col0, 0), min(col1, width)
    row0, row1 = max(row0, 0), min(row1, height)
    if col0 >= col1 or row0 >= row1:
        raise GroundingError(
            ErrorCode.GROUNDING_FAILED,
            f"box ({bbox.x_min:.1f}, {bbox.y_min:.1f})-({bbox.x_max:.1f}, {bbox.y_max:.1f}) "
            f"is outside the {width}x{height} image",
        )
    area = (col1 - col0) * (row1 - row0)
    stride = max(1, math.ceil(math.sqrt(area / max_samples)))
    return BoxPixels(row0, row1, col0, col1, stride)


def block_means(
    patch: npt.NDArray[np.floating[Any]], block: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Average the valid depths of ``patch`` over block×block tiles (edge tiles may be partial).

    Returns each kept tile's mean depth and the mean (row, col) of its valid pixels, in patch
    coordinates. A tile is kept when at least half its pixels are valid; if none is, every tile
    with a valid pixel is.
    """
    h, w = patch.shape
    b = max(1, min(block, h, w))
    tiles_h, tiles_w = -(-h // b), -(-w // b)
    padded = np.zeros((tiles_h * b, tiles_w * b), dtype=np.float64)
    padded[:h, :w] = patch
    valid = np.isfinite(padded) & (padded > 0)
    ones = valid.astype(np.float64)
    values = np.where(valid, padded, 0.0)
    # Sums over tiles as b strided slices (fast) rather than reductions over length-b axes.
    across = [ones[:, j::b] for j in range(b)]  # (rows, tiles_w) per column offset j
    down = [ones[i::b, :] for i in range(b)]  # (tiles_h, cols) per row offset i
    per_row = sum(across[1:], across[0])  # valid pixels per row within each tile column
    per_col = sum(down[1:], down[0])
    count = sum((per_row[i::b] for i in range(1, b)), per_row[0::b])
    keep = count * 2 >= b * b
    if not keep.any():
        keep = count > 0
    row_sum = sum((i * per_row[i::b] for i in range(1, b)), np.zeros_like(count))
    col_sum = sum((j * per_col[:, j::b] for j in range(1, b)), np.zeros_like(count))
    depth_rows = sum((values[:, j::b] for j in range(1, b)), values[:, 0::b])
    depth_sum = sum((depth_rows[i::b] for i in range(1, b)), depth_rows[0::b])
    n = count[keep]
    tile_rows, tile_cols = np.nonzero(keep)
    means: FloatArray = depth_sum[keep] / n
    return means, tile_rows * b + row_sum[keep] / n, tile_cols * b + col_sum[keep] / n


@np.errstate(all="ignore")  # log and products of extreme depths: checked by the caller
def foreground(depth: DepthImage, box: BoxPixels, params: GroundingParameters) -> Foreground:
    """Return the box's nearest dense depth cluster (GroundingError if no depth is valid)."""
    s = box.stride
    patch = depth[box.row0 : box.row1 : s, box.col0 : box.col1 : s]
    valid = int(np.count_nonzero(np.isfinite(patch) & (patch > 0)))
    if valid == 0:
        raise GroundingError(
            ErrorCode.INVALID_DEPTH,
            f"no valid depth in the box's {patch.size} sampled pixels (columns {box.col0}.."
            f"{box.col1 - 1}, rows {box.row0}..{box.row1 - 1})",
        )
    z, rows, cols = block_means(patch, params.depth_block)
    log_z = np.log(z)
    low = float(log_z.min())
    bins = np.floor((log_z - low) / params.depth_bin).astype(np.int64)
    counts = np.bincount(bins).astype(np.float64)
    padded = np.concatenate(([0.0], counts, [0.0]))
    smooth = 0.25 * padded[:-2] + 0.5 * padded[1:-1] + 0.25 * padded[2:]
    dense = smooth >= max(params.dense_bin_share * z.size, 0.5)
    edges = np.diff(np.concatenate(([0], dense.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if starts.size == 0:
        member = np.ones(z.size, dtype=bool)
        share = 1.0
    else:
        cumulative = np.concatenate(([0.0], np.cumsum(counts)))
        shares = (cumulative[ends] - cumulative[starts]) / z.size
        big = np.flatnonzero(shares >= params.min_cluster_share)
        pick = int(big[0]) if big.size else int(np.argmax(shares))
        member = (bins >= starts[pick]) & (bins < ends[pick])
        share = float(shares[pick])
    return Foreground(
        cols=cols[member] * s + box.col0,
        rows=rows[member] * s + box.row0,
        depths=z[member],
        share=share,
        valid=valid,
    )


def medians(*columns: FloatArray) -> list[float]:
    """Return ``np.median`` of each of equally long 1-D arrays of finite values (NaN if empty).

    One partition for all of them: three ``np.median`` calls were a fifth of a request's time
    in grounding, mostly their checks and dispatch on arrays of a few hundred values.
    """
    stacked = np.stack(columns)
    n = stacked.shape[1]
    if n == 0:
        return [math.nan] * len(columns)
    k = n // 2
    if n % 2:
        middle = np.partition(stacked, k, axis=1)[:, k]
    else:
        halves = np.partition(stacked, (k - 1, k), axis=1)
        middle = (halves[:, k - 1] + halves[:, k]) / 2.0
    return [float(v) for v in middle]


@np.errstate(all="ignore")  # overflow shows up as a non-finite result, checked below
def robust_goal(
    depth: DepthImage,
    query: GoalQuery,
    params: GroundingParameters,
    free_space: FreeSpace | None = None,
) -> GoalEstimate:
    """Estimate target and goal by langnav's robust method (see the module docstring)."""
    k = query.intrinsics
    rotation = check_inputs(depth, query)
    frame = query.camera_to_map.parent_frame
    if free_space is not None and free_space.frame_id != frame.lstrip("/"):
        raise GroundingError(
            ErrorCode.GROUNDING_FAILED,
            f"the map is in frame {free_space.frame_id!r} but the goal is in {frame!r}",
        )
    box = box_pixels(query.bbox, k.width, k.height, params.box_shrink, params.max_depth_samples)
    fg = foreground(depth, box, params)
    z, a, b = medians(fg.depths, (fg.cols - k.cx) / k.fx, (fg.rows - k.cy) / k.fy)
    target = to_map(query, rotation, np.array([a * z, b * z, z], dtype=np.float64))
    base = query.robot_position or query.camera_to_map.translation
    robot = (base.x, base.y)
    dx, dy = float(target[0]) - robot[0], float(target[1]) - robot[1]
    distance = math.hypot(dx, dy)
    require_finite("target", *target, distance)
    standoff = query_standoff(query, params)
    reached = distance <= standoff
    snapped: float | None = None
    if reached:
        if query.robot_position is None:
            # Without the base, "where the robot stands" is unknown: the camera's floor point
            # is ahead of the base, towards the target.
            raise GroundingError(
                ErrorCode.GROUNDING_FAILED,
                f"target is closer than the standoff: {query.label!r} at {distance:.2f} m on "
                f"the floor, standoff {standoff:.2f} m (and no robot position to stay at)",
            )
        goal_x, goal_y = robot
        # The robot stands there: the map has nothing to correct.
        snapped = None if free_space is None else 0.0
    else:
        goal_x = float(target[0]) - standoff * dx / distance
        goal_y = float(target[1]) - standoff * dy / distance
        if free_space is not None:
            snap = free_space.snap((goal_x, goal_y), robot, params.max_snap_m)
            goal_x, goal_y, snapped = snap.x, snap.y, snap.moved_m
    to_target = (float(target[0]) - goal_x, float(target[1]) - goal_y)
    if math.hypot(*to_target) < MIN_FACING_M:
        # Right below the camera: keep the heading the camera looks along.
        to_target = (float(rotation[0, 2]), float(rotation[1, 2]))
    yaw = math.atan2(to_target[1], to_target[0])
    pixel = (k.cx + k.fx * a, k.cy + k.fy * b)
    require_finite("goal", goal_x, goal_y, yaw, *pixel)
    return GoalEstimate(
        target=Point3(x=float(target[0]), y=float(target[1]), z=float(target[2])),
        goal=NavGoal(frame_id=frame, position=Point3(x=goal_x, y=goal_y, z=0.0), yaw=yaw),
        depth_m=z,
        pixel=pixel,
        standoff_m=standoff,
        method=GroundingMethod.ROBUST,
        snapped_m=snapped,
        reached=reached,
    )
