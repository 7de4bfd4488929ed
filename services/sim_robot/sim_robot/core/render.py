"""A numpy ray caster: RGB, depth along the optical axis, instance ids, RealSense-like sensor depth.

Rays go through pixel centres; in the optical frame a ray is ``((u − cx)/fx, (v − cy)/fy, 1)``,
so its hit parameter ``t`` *is* the depth along the optical axis (not the ray length).

How a frame is made (every step vectorized over pixels, float32):

1. The floor plane, over the rows below the horizon only: checkerboard, far tiles fade to their
   mean colour (no moiré), then the floor patches inside their projected rectangles.
2. Every primitive (:mod:`~sim_robot.core.primitives`: yawed box, upright cylinder, sphere;
   walls are boxes) is culled against the
   frustum (all primitives' corners projected at once), drawn nearest first, and skipped when
   the pixels its bounding box projects to are all nearer already. A box is drawn face by face:
   only the faces that look at the camera, each over its own projected rectangle.
3. Each pixel keeps a *surface id*: one per flat face (per-face normal), per facet of a cylinder
   side (24) or of a sphere (16 × 8), per floor colour. Each surface has a precomputed shaded
   colour (Lambert with a key, a fill and a floor-bounce light + ambient) and an instance id,
   so RGB and segmentation are one table look-up each.
4. The sensor depth (:class:`~sim_robot.core.depth.SensorDepth`): ideal inside the range (0
   outside), or with :class:`~sim_robot.core.world.DepthNoise`: z² Gaussian noise (i.i.d. per
   pixel, taken at a random offset from a table of four frames' worth of normals drawn once per
   renderer), the stereo occlusion band, edge holes, dropout.

Instance ids: 0 nothing (background), 1 the floor, then one per wall, then the ceiling (if any),
then one per object (the parts of a compound object share their object's id), then one per
other robot in the frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from shared.messages import BBox
from sim_robot.core.colours import dominant_colours
from sim_robot.core.depth import SensorDepth
from sim_robot.core.ground_truth import GroundTruthFrame, VisibleObject, thumbnail
from sim_robot.core.primitives import (
    Z_NEAR,
    Primitive,
    Surfaces,
    View,
    ceiling_primitive,
    part_primitive,
    wall_primitive,
)
from sim_robot.core.world import World

BACKGROUND_ID = 0
FLOOR_ID = 1

_FLOOR_FADE_TILES = 40.0  # checker tiles further than this many tiles are drawn in their mean


class Planar(Protocol):
    """Anything with a planar pose (``shared.messages.Pose2D``, ``world.Pose``)."""

    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def yaw(self) -> float: ...


@dataclass(frozen=True)
class Frame:
    """One rendered frame.

    ``depth`` is what the sensor reports (metres along the optical axis, 0 = invalid, noise and
    holes per the camera's noise model); ``true_depth`` is the exact depth of every pixel that
    hits something (0 = nothing), before range limits and noise. ``instances`` and ``visible``
    come from the exact geometry, never from the noisy depth.
    """

    rgb: np.ndarray
    depth: np.ndarray
    instances: np.ndarray
    visible: tuple[VisibleObject, ...]
    true_depth: np.ndarray

    def ground_truth(self, stamp: float) -> GroundTruthFrame:
        """Return what the VLM simulator needs to know about this frame once published."""
        height, width = self.depth.shape
        return GroundTruthFrame(
            stamp=stamp,
            width=width,
            height=height,
            thumbnail=thumbnail(self.rgb),
            visible=self.visible,
        )


STILL_TOLERANCE = 1e-5
"""A view whose camera pose and other robots' poses are all within this (m, rad) of the last
one's is that view: 10 µm and 10 µrad, a two-hundredth of a pixel 1 m away (a pixel spans
~2 mrad). A robot held still by tiny speed limits creeps by less than this between frames."""


@dataclass(frozen=True)
class _Still:
    """The geometry of the last view rendered: all but the sensor noise of its frames."""

    camera: np.ndarray
    """The camera pose (4×4) it was rendered from."""
    others: np.ndarray
    """The other robots' planar poses (n×3: x, y, yaw)."""
    rgb: np.ndarray
    instances: np.ndarray
    visible: tuple[VisibleObject, ...]
    depth: np.ndarray
    """Exact depth, inf where nothing is hit (the sensor model tells the two apart)."""
    true_depth: np.ndarray

    def shows(self, camera: np.ndarray, others: np.ndarray) -> bool:
        """Whether a camera at ``camera`` with robots at ``others`` sees this same view."""
        return (
            others.shape == self.others.shape
            and float(np.abs(camera - self.camera).max()) <= STILL_TOLERANCE
            and (others.size == 0 or float(np.abs(others - self.others).max()) <= STILL_TOLERANCE)
        )


def _planar(poses: Sequence[Planar]) -> np.ndarray:
    return np.array([(p.x, p.y, p.yaw) for p in poses], dtype=np.float64).reshape(-1, 3)


class Renderer:
    """Render a world's camera view from any camera pose, other robots included."""

    def __init__(self, world: World, *, seed: int | None = None) -> None:
        """Prepare the world's primitives; ``seed`` overrides the camera noise model's seed."""
        self.world = world
        cam = world.camera
        self.width, self.height = cam.width, cam.height
        self.fx, self.fy, self.cx, self.cy = cam.intrinsics
        self.ray_x = ((np.arange(self.width) - self.cx) / self.fx).astype(np.float32)[None, :]
        self.ray_y = ((np.arange(self.height) - self.cy) / self.fy).astype(np.float32)[:, None]
        self._sensor_depth = SensorDepth(cam, seed=seed)
        self.labels: dict[int, str] = {}
        """Label of every object instance id (other robots: ``robot_label``)."""
        surfaces = Surfaces()
        surfaces.add(world.background, BACKGROUND_ID, None)
        floor = world.floor
        up = [np.array([0.0, 0.0, 1.0])]
        a, b = floor.colour, floor.colour2
        mean = ((a[0] + b[0]) // 2, (a[1] + b[1]) // 2, (a[2] + b[2]) // 2)
        self._floor_sids = (
            surfaces.add(a, FLOOR_ID, up),
            surfaces.add(b, FLOOR_ID, up),
            surfaces.add(mean, FLOOR_ID, up),
        )
        self._patches = [
            (patch, surfaces.add(patch.colour, FLOOR_ID, up)) for patch in floor.patches
        ]
        self._primitives: list[Primitive] = []
        next_id = FLOOR_ID + 1
        for wall in world.walls:
            self._primitives.append(wall_primitive(surfaces, next_id, wall))
            next_id += 1
        if world.ceiling is not None:
            self._primitives.append(ceiling_primitive(surfaces, next_id, world.ceiling))
            next_id += 1
        for obj in world.objects:
            self.labels[next_id] = obj.label
            for part in obj.parts:
                self._primitives.append(
                    part_primitive(
                        surfaces,
                        next_id,
                        obj.part_colour(part),
                        part,
                        obj.pose.x,
                        obj.pose.y,
                        obj.pose.yaw,
                    )
                )
            next_id += 1
        self.first_robot_id = next_id
        """Instance id of the first other robot in a frame (then one more per robot)."""
        self._hidden: set[int] = set()
        """Object instances left out of every view (the simulator's "moved away")."""
        self.robot_label = world.robot.label
        self._still: _Still | None = None
        self._palette = np.asarray(surfaces.colours, dtype=np.uint8)
        self._instance_of = np.asarray(surfaces.instances, dtype=np.int32)
        self._corners = (
            np.stack([p.corners() for p in self._primitives])
            if self._primitives
            else np.zeros((0, 8, 3))
        )

    def hide(self, label: str, hidden: bool = True) -> list[str]:
        """Leave every object labelled ``label`` out of the views (``hidden`` false: draw it
        again); return the labels hidden now."""
        ids = {i for i, name in self.labels.items() if name == label}
        self._hidden = self._hidden | ids if hidden else self._hidden - ids
        self._still = None  # the next view is drawn anew
        return sorted({self.labels[i] for i in self._hidden})

    def render(self, camera_to_map: np.ndarray, others: Sequence[Planar] = ()) -> Frame:
        """Render the view of a camera whose optical frame has pose ``camera_to_map`` (4×4).

        ``others`` are the planar poses (base_link in map) of the other robots in the world,
        drawn with the world's robot body and labelled ``robot_label``.
        A view unchanged since the last one drawn (camera and other robots within
        :data:`STILL_TOLERANCE` of where they were then) reuses its geometry, read-only; only
        the sensor noise is drawn anew. A standing robot's camera then costs a tenth of a
        moving one's.
        """
        camera = np.array(camera_to_map, dtype=np.float64)
        planar = _planar(others)
        still = self._still
        if still is None or not still.shows(camera, planar):
            still = self._geometry(camera, planar, others)
            self._still = still
        return Frame(
            rgb=still.rgb,
            depth=self._sensor_depth(still.depth),
            instances=still.instances,
            visible=still.visible,
            true_depth=still.true_depth,
        )

    def _geometry(
        self, camera_to_map: np.ndarray, planar: np.ndarray, others: Sequence[Planar]
    ) -> _Still:
        view = View(self, camera_to_map)
        self._floor(view)
        palette, instance_of = self._palette, self._instance_of
        primitives = self._primitives
        corners = self._corners
        labels = self.labels
        if self._hidden:
            keep = [i for i, p in enumerate(primitives) if p.instance not in self._hidden]
            primitives = [primitives[i] for i in keep]
            corners = corners[keep]
        if others:
            dynamic = Surfaces(start=len(self._palette))
            extra = self._robots(dynamic, others)
            primitives = primitives + extra
            corners = np.concatenate([corners, np.stack([p.corners() for p in extra])])
            palette = np.concatenate([palette, np.asarray(dynamic.colours, dtype=np.uint8)])
            instance_of = np.concatenate(
                [instance_of, np.asarray(dynamic.instances, dtype=np.int32)]
            )
            robot_ids = range(self.first_robot_id, self.first_robot_id + len(others))
            labels = labels | dict.fromkeys(robot_ids, self.robot_label)
        self._draw(view, primitives, corners)
        rgb: np.ndarray = np.take(palette, view.sid, axis=0)  # 4× faster than palette[sid]
        instances: np.ndarray = np.take(instance_of, view.sid)
        depth = view.depth
        visible = self._visible(view, instances, depth, labels, palette)
        true_depth = np.where(np.isfinite(depth), depth, np.float32(0.0))
        for array in (rgb, instances, depth, true_depth):
            array.flags.writeable = False  # shared by every frame of a still view
        return _Still(camera_to_map, planar, rgb, instances, visible, depth, true_depth)

    def _robots(self, surfaces: Surfaces, others: Sequence[Planar]) -> list[Primitive]:
        body = self.world.robot
        return [
            part_primitive(
                surfaces,
                self.first_robot_id + k,
                body.part_colour(part),
                part,
                pose.x,
                pose.y,
                pose.yaw,
            )
            for k, pose in enumerate(others)
            for part in body.parts
        ]

    def _draw(self, view: View, primitives: list[Primitive], corners: np.ndarray) -> None:
        if not primitives:
            return
        local = view.to_camera(corners)  # (P, 8, 3)
        z = local[:, :, 2]
        in_front = z > Z_NEAR
        candidates = in_front.any(axis=1)
        # Frustum test, for the primitives wholly in front of the near plane, all at once.
        whole = in_front.all(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = view.fx * local[:, :, 0] / z + view.cx
            v = view.fy * local[:, :, 1] / z + view.cy
        outside = (
            (u.max(axis=1) < -1)
            | (u.min(axis=1) > view.width)
            | (v.max(axis=1) < -1)
            | (v.min(axis=1) > view.height)
        )
        candidates &= ~(whole & outside)
        distance = np.linalg.norm(corners.mean(axis=1) - view.origin, axis=1)
        for k in np.flatnonzero(candidates)[np.argsort(distance[candidates], kind="stable")]:
            rect = view.rect(local[k])
            if rect is None or view.hidden(rect, max(float(z[k].min()), Z_NEAR)):
                continue
            primitives[k].draw(view, local[k])

    def _floor(self, view: View) -> None:
        oz = float(view.origin[2])
        if oz <= 0.0:
            return
        # Rows where some ray points down: dz is linear in u, so its row minimum is at an end.
        dz = view.d[2]
        ends = np.minimum(dz[:, 0], dz[:, -1])
        rows = np.flatnonzero(ends < 0.0)
        if rows.size == 0:
            return
        rect = (int(rows[0]), int(rows[-1]) + 1, 0, view.width)
        dx, dy, dzr = view.rays(rect)
        with np.errstate(divide="ignore"):
            t = np.where(dzr < 0.0, -oz / dzr, np.inf).astype(np.float32)
        hit = np.isfinite(t)
        ox, oy = float(view.origin[0]), float(view.origin[1])
        inv_tile = 1.0 / self.world.floor.tile
        with np.errstate(invalid="ignore"):
            gx = np.floor((ox + t * dx) * inv_tile)
            gy = np.floor((oy + t * dy) * inv_tile)
            parity = np.fmod(gx + gy, 2.0) != 0.0
        first, second, far = self._floor_sids
        sid = np.where(parity, second, first)
        sid[t > _FLOOR_FADE_TILES * self.world.floor.tile] = far
        view.write(rect, t, hit, sid, FLOOR_ID)
        for patch, patch_sid in self._patches:
            (x0, y0), (x1, y1) = patch.min, patch.max
            corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x0, y1, 0.0], [x1, y1, 0.0]])
            prect = view.rect(view.to_camera(corners))
            if prect is None:
                continue
            v0, v1, u0, u1 = prect
            v0, v1 = max(v0, rect[0]), min(v1, rect[1])
            if v0 >= v1:
                continue
            pr = (v0, v1, u0, u1)
            pdx, pdy, _ = view.rays(pr)
            pt = view.depth[v0:v1, u0:u1]
            with np.errstate(invalid="ignore"):
                hx, hy = ox + pt * pdx, oy + pt * pdy
                inside = (hx >= x0) & (hx <= x1) & (hy >= y0) & (hy <= y1)
            np.copyto(view.sid[v0:v1, u0:u1], patch_sid, where=inside)

    def _visible(
        self,
        view: View,
        instances: np.ndarray,
        depth: np.ndarray,
        labels: dict[int, str],
        palette: np.ndarray,
    ) -> tuple[VisibleObject, ...]:
        out = []
        for instance, label in labels.items():
            union = view.touched.get(instance)
            if union is None:
                continue
            v0, v1, u0, u1 = union
            mask = instances[v0:v1, u0:u1] == instance
            count = int(np.count_nonzero(mask))
            if count == 0:
                continue
            rows = np.flatnonzero(mask.any(axis=1))
            cols = np.flatnonzero(mask.any(axis=0))
            bbox = BBox(
                x_min=float(u0 + cols[0]),
                y_min=float(v0 + rows[0]),
                x_max=float(u0 + cols[-1] + 1),
                y_max=float(v0 + rows[-1] + 1),
            )
            distance = float(np.median(depth[v0:v1, u0:u1][mask]))
            # The colours as drawn (shaded), from the surfaces its pixels show.
            shown = np.bincount(view.sid[v0:v1, u0:u1][mask])
            surfaces = np.flatnonzero(shown)
            colours = dominant_colours(
                (tuple(int(c) for c in palette[sid]), int(shown[sid])) for sid in surfaces
            )
            out.append(VisibleObject(label, instance, bbox, count, distance, colours))
        return tuple(out)
