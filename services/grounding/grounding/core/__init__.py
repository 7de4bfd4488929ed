"""Grounding's pure core: a box plus aligned depth to a target point and a map goal.

Two estimators: :mod:`~grounding.core.paper` (the paper's method, exactly) and
:mod:`~grounding.core.robust` (langnav's default); :func:`estimate_goal` runs the one a query
asks for. :mod:`~grounding.core.freespace` prepares occupancy grids for the robust goal's
free-space check. No I/O here: arrays and messages in, messages out.
"""

from __future__ import annotations

from grounding.core.common import (
    DEFAULT_STANDOFF_M,
    DEFAULT_WINDOW_RADIUS,
    PAPER_STANDOFFS,
    DepthImage,
    GroundingError,
    GroundingParameters,
    normalize_label,
    pixel_index,
)
from grounding.core.freespace import FreeSpace, Snap
from grounding.core.paper import back_project, paper_goal, window_min_depth
from grounding.core.robust import box_pixels, foreground, robust_goal
from shared.geometry import box_region
from shared.messages import BBox, ErrorCode, GoalEstimate, GoalQuery, GroundingMethod

__all__ = [
    "DEFAULT_STANDOFF_M",
    "DEFAULT_WINDOW_RADIUS",
    "PAPER_STANDOFFS",
    "DepthImage",
    "FreeSpace",
    "GroundingError",
    "GroundingParameters",
    "Snap",
    "back_project",
    "box_pixels",
    "crop_query",
    "estimate_goal",
    "foreground",
    "normalize_label",
    "paper_goal",
    "pixel_index",
    "robust_goal",
    "window_min_depth",
]


def estimate_goal(
    depth: DepthImage,
    query: GoalQuery,
    params: GroundingParameters,
    free_space: FreeSpace | None = None,
) -> GoalEstimate:
    """Estimate target and goal with the query's method (the default when it names none).

    ``depth`` may be a crop (``query.depth_offset``); the estimate is the one of the whole image.
    ``free_space`` is the robot's map for the robust goal's check; ``paper`` never uses it.
    """
    local = crop_query(depth, query, params)
    if params.method_for(query) is GroundingMethod.PAPER:
        estimate = paper_goal(depth, local, params)
    else:
        estimate = robust_goal(depth, local, params, free_space)
    if query.depth_offset is None:
        return estimate
    x0, y0 = query.depth_offset
    u, v = estimate.pixel
    return estimate.model_copy(update={"pixel": (u + x0, v + y0)})


def crop_query(depth: DepthImage, query: GoalQuery, params: GroundingParameters) -> GoalQuery:
    """Return ``query`` in the pixel coordinates of its depth crop (itself for a whole image).

    A crop at ``depth_offset`` is a pinhole camera of its own: the same focal lengths, the
    principal point and the box shifted by the offset. GroundingError if the crop leaves the
    intrinsics' image or lacks pixels the method reads (the box, and the paper's window).
    """
    k = query.intrinsics
    if query.depth_offset is None or depth.ndim != 2:
        return query  # the whole image, or check_inputs says what is wrong with the depth
    x0, y0 = query.depth_offset
    rows, cols = depth.shape
    if x0 + cols > k.width or y0 + rows > k.height:
        raise GroundingError(
            ErrorCode.INVALID_DEPTH,
            f"the {cols}x{rows} depth crop at ({x0}, {y0}) does not fit the {k.width}x{k.height} "
            "image of the intrinsics",
        )
    paper = params.method_for(query) is GroundingMethod.PAPER
    radius = query.window_radius if query.window_radius is not None else params.window_radius
    c0, r0, c1, r1 = box_region(query.bbox, k.width, k.height, radius if paper else 0)
    if c0 < c1 and r0 < r1 and not (x0 <= c0 and c1 <= x0 + cols and y0 <= r0 and r1 <= y0 + rows):
        raise GroundingError(
            ErrorCode.INVALID_DEPTH,
            f"the {cols}x{rows} depth crop at ({x0}, {y0}) does not hold the pixels "
            f"[{c0}, {c1}) x [{r0}, {r1}) the estimate reads; send more depth around the box "
            f"(LANGNAV_COORDINATOR_DEPTH_MARGIN_PX >= the window radius {radius})",
        )
    b = query.bbox
    return query.model_copy(
        update={
            "intrinsics": k.model_copy(
                update={"width": cols, "height": rows, "cx": k.cx - x0, "cy": k.cy - y0}
            ),
            "bbox": BBox(
                x_min=b.x_min - x0, y_min=b.y_min - y0, x_max=b.x_max - x0, y_max=b.y_max - y0
            ),
        }
    )
