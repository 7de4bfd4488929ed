"""Where a detection is in the map: the grounding service asked for one box of one capture."""

from __future__ import annotations

from coordinator.adapters.robot import RobotLink
from coordinator.config import CoordinatorSettings
from coordinator.core.frames import Capture, depth_for_box
from shared import keys
from shared.bus import Bus, query_model
from shared.messages import Detection, GoalEstimate, GoalQuery, encode


def ground(
    bus: Bus,
    settings: CoordinatorSettings,
    link: RobotLink,
    view: Capture,
    detection: Detection,
    request_id: str,
) -> GoalEstimate:
    """Ask grounding for the goal of ``detection``; raises ``BusError``, or ``ValueError`` when
    the depth image is unusable."""
    depth, offset = depth_for_box(view.pair.depth, detection.bbox, settings.depth_margin_px)
    return query_model(
        bus,
        keys.grounding_goal(),
        GoalEstimate,
        depth,
        attachment=encode(
            GoalQuery(
                request_id=request_id,
                label=detection.label,
                bbox=detection.bbox,
                intrinsics=view.intrinsics,
                camera_to_map=view.camera_to_map,
                method=settings.grounding_method,
                robot=link.name,
                robot_position=view.base_in_map,
                depth_offset=offset,
            )
        ),
        timeout=settings.grounding_timeout_s,
        service="grounding",
    )
