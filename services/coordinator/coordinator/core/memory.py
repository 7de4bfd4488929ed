"""Object memory: what the robots' VLM saw, where it is in the map, and when.

Pure: no bus, no database (the journal stores what :class:`ObjectMemory` hands it). Objects are
shared by the robots of a *site* (robots on one map; by default every robot of the coordinator):
a robot asking for something it never saw itself finds what another robot of its site saw.
A sighting of a label near a remembered object of that label (``merge_radius_m``) updates that
object instead of adding one. An object is forgotten when contradicted: the robot looked where
it should be (the position projects into the camera's image, within range) and the VLM did not
see it. Beyond ``max_objects`` the oldest sightings go first.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping

import numpy as np

from shared.geometry import transform_matrix
from shared.messages import CameraIntrinsics, NavGoal, Point3, RememberedObject, Transform

DEFAULT_SITE = "default"


def same_label(a: str, b: str) -> bool:
    """Whether two labels name the same kind of object (case and spacing aside)."""
    return " ".join(a.casefold().split()) == " ".join(b.casefold().split())


def in_view(
    point: Point3,
    camera_to_map: Transform,
    intrinsics: CameraIntrinsics,
    *,
    max_range_m: float,
    margin_px: float = 20.0,
) -> bool:
    """Whether a map point projects into the image (``margin_px`` inside) within range.

    The camera frame is the optical one (z forward, x right, y down), as grounding assumes.
    Occlusion is not known here: a point behind a wall in the image's direction counts as in
    view, so the range bound is what keeps such a point from being "contradicted".
    """
    inverse = np.linalg.inv(transform_matrix(camera_to_map))
    x, y, z, _ = inverse @ np.array([point.x, point.y, point.z, 1.0])
    if not 0.1 < z <= max_range_m:
        return False
    u = intrinsics.fx * x / z + intrinsics.cx
    v = intrinsics.fy * y / z + intrinsics.cy
    return bool(
        margin_px <= u <= intrinsics.width - margin_px
        and margin_px <= v <= intrinsics.height - margin_px
    )


def approach_goal(
    robot: tuple[float, float], target: Point3, standoff_m: float, frame_id: str
) -> NavGoal:
    """Return a goal ``standoff_m`` short of ``target`` on the way from ``robot``, facing it."""
    dx, dy = target.x - robot[0], target.y - robot[1]
    distance = math.hypot(dx, dy)
    yaw = math.atan2(dy, dx) if distance > 1e-6 else 0.0
    back = min(standoff_m, distance)
    position = Point3(x=target.x - back * math.cos(yaw), y=target.y - back * math.sin(yaw))
    return NavGoal(frame_id=frame_id, position=position, yaw=yaw)


def ago(seconds: float) -> str:
    """Say how long ago, in words ("just now", "2 minutes ago", "3 hours ago")."""
    if seconds < 60:
        return "just now"
    for unit, size in (("day", 86400), ("hour", 3600), ("minute", 60)):
        if seconds >= size:
            count = int(seconds // size)
            return f"{count} {unit}{'s' if count != 1 else ''} ago"
    return "just now"  # pragma: no cover - the loop returns for anything >= 60 s


class ObjectMemory:
    """Remembered objects of every site, thread-safe; the caller persists what changes."""

    def __init__(
        self,
        *,
        sites: Mapping[str, str] | None = None,
        merge_radius_m: float = 0.75,
        max_objects: int = 500,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self._sites = dict(sites or {})
        self.merge_radius_m = merge_radius_m
        self.max_objects = max_objects
        self._clock = clock
        self._objects: dict[str, RememberedObject] = {}
        self._lock = threading.Lock()

    def site(self, robot: str) -> str:
        """Return the site a robot belongs to."""
        return self._sites.get(robot, DEFAULT_SITE)

    def load(self, objects: Iterable[RememberedObject]) -> None:
        """Take back what was remembered before a restart."""
        with self._lock:
            for obj in objects:
                self._objects[obj.object_id] = obj

    def observe(
        self,
        robot: str,
        label: str,
        position: Point3,
        *,
        description: str | None = None,
        seen_at: float | None = None,
        thumbnail_jpeg: str | None = None,
    ) -> tuple[RememberedObject, list[str]]:
        """Remember a sighting; return the object kept and the ids of objects dropped for room.

        A sighting of the same label within ``merge_radius_m`` of a remembered one of the same
        site is that object, seen again: it keeps its id and takes the new position and time.
        """
        seen = self._clock() if seen_at is None else seen_at
        site = self.site(robot)
        with self._lock:
            match = min(
                (
                    o
                    for o in self._objects.values()
                    if self.site(o.robot) == site
                    and same_label(o.label, label)
                    and _distance(o.position, position) <= self.merge_radius_m
                ),
                key=lambda o: _distance(o.position, position),
                default=None,
            )
            kept = RememberedObject(
                object_id=match.object_id if match is not None else uuid.uuid4().hex,
                label=label,
                description=description or (match.description if match is not None else None),
                position=position,
                robot=robot,
                seen_at=seen,
                thumbnail_jpeg=thumbnail_jpeg
                or (match.thumbnail_jpeg if match is not None else None),
            )
            self._objects[kept.object_id] = kept
            dropped: list[str] = []
            if len(self._objects) > self.max_objects:
                oldest = sorted(self._objects.values(), key=lambda o: o.seen_at)
                for obj in oldest[: len(self._objects) - self.max_objects]:
                    del self._objects[obj.object_id]
                    dropped.append(obj.object_id)
            return kept, dropped

    def objects(self, robot: str | None = None) -> list[RememberedObject]:
        """Return what ``robot``'s site remembers (every site's with None), newest first."""
        with self._lock:
            found = [
                o
                for o in self._objects.values()
                if robot is None or self.site(o.robot) == self.site(robot)
            ]
        return sorted(found, key=lambda o: o.seen_at, reverse=True)

    def labels(self, robot: str) -> list[RememberedObject]:
        """Return one object per label of ``robot``'s site (the newest sighting), newest first."""
        out: list[RememberedObject] = []
        for obj in self.objects(robot):
            if not any(same_label(obj.label, o.label) for o in out):
                out.append(obj)
        return out

    def nearest(self, robot: str, point: Point3, count: int = 3) -> list[RememberedObject]:
        """Return the ``count`` remembered objects of ``robot``'s site nearest ``point``."""
        return sorted(self.objects(robot), key=lambda o: _distance(o.position, point))[:count]

    def contradicted(
        self,
        robot: str,
        label: str,
        camera_to_map: Transform,
        intrinsics: CameraIntrinsics,
        *,
        max_range_m: float,
        before: float,
    ) -> list[str]:
        """Forget the objects of ``label`` the camera looked at and did not see; return their ids.

        Only sightings older than ``before`` (the frame's time) count: what was seen in this
        very frame is not contradicted by it.
        """
        with self._lock:
            gone = [
                o.object_id
                for o in self._objects.values()
                if self.site(o.robot) == self.site(robot)
                and same_label(o.label, label)
                and o.seen_at < before
                and in_view(o.position, camera_to_map, intrinsics, max_range_m=max_range_m)
            ]
            for object_id in gone:
                del self._objects[object_id]
        return gone


def _distance(a: Point3, b: Point3) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)
