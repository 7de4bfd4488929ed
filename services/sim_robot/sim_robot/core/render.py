"""A numpy ray caster: RGB, depth along the optical axis, instance ids, RealSense-like sensor depth.

Rays go through pixel centres; in the optical frame a ray is ``((u − cx)/fx, (v − cy)/fy, 1)``,
so its hit parameter ``t`` *is* the depth along the optical axis (not the ray length).

How a frame is made (every step vectorized over pixels, float32):

1. The floor plane, over the rows below the horizon only: checkerboard, far tiles fade to their
   mean colour (no moiré), then the floor patches inside their projected rectangles.
2. Every primitive (yawed box, upright cylinder, sphere; walls are boxes) is culled against the
   frustum (all primitives' corners projected at once), drawn nearest first, and skipped when
   the pixels its bounding box projects to are all nearer already. A box is drawn face by face:
   only the faces that look at the camera, each over its own projected rectangle.
3. Each pixel keeps a *surface id*: one per flat face (per-face normal), per facet of a cylinder
   side (24) or of a sphere (16 × 8), per floor colour. Each surface has a precomputed shaded
   colour (Lambert with a key, a fill and a floor-bounce light + ambient) and an instance id,
   so RGB and segmentation are one table look-up each.
4. The sensor depth: ideal inside the range (0 outside), or with :class:`~sim_robot.core.world.
   DepthNoise`: z² Gaussian noise (i.i.d. per pixel, taken at a random offset from a table of
   four frames' worth of normals drawn once per renderer), the stereo occlusion band, edge
   holes, dropout.

Instance ids: 0 nothing (background), 1 the floor, then one per wall, then the ceiling (if any),
then one per object (the parts of a compound object share their object's id), then one per
other robot in the frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from shared.messages import BBox
from sim_robot.core.colours import dominant_colours
from sim_robot.core.ground_truth import GroundTruthFrame, VisibleObject, thumbnail
from sim_robot.core.world import BoxPart, Ceiling, Colour, CylinderPart, SpherePart, Wall, World

BACKGROUND_ID = 0
FLOOR_ID = 1

_T_MIN = 1e-4  # ignore hits at the ray origin
_Z_NEAR = 1e-2  # near plane for projecting bounding boxes
_FAR = 1e4  # stands in for "no hit" where depths are compared
_FLOOR_FADE_TILES = 40.0  # checker tiles further than this many tiles are drawn in their mean
_CEILING_THICKNESS = 0.05
_CYLINDER_FACETS = 24
_SPHERE_LON, _SPHERE_LAT = 16, 8
_SHADOW_MARGIN_PX = 0.5  # disparity slack before a pixel counts as hidden from the 2nd imager
_NORMAL_TABLE_FRAMES = 4  # frames' worth of standard normals drawn once, for the z² noise


def _towards(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


# (strength, unit vector towards the light). The key light shines from −x (behind a robot
# looking along +x, as in the shipped worlds) and the fill light from −x/−y, so that the four
# sides and the top of a box all get clearly different shades (0.40 … 0.93); light bounced
# off the floor brightens what faces down (ceilings, table undersides) to 0.65.
_AMBIENT = 0.4
_LIGHTS = (
    (0.55, _towards(150.0, 40.0)),
    (0.2, _towards(210.0, 16.7)),
    (0.25, _towards(0.0, -90.0)),
)

# Corners of a box are indexed by bits (x, y, z): bit set = the + half-extent.
_BOX_FACES = {
    (axis, sign): [i for i in range(8) if bool(i & (1 << axis)) == (sign > 0)]
    for axis in range(3)
    for sign in (1, -1)
}
_BOX_FACE_ORDER = [(axis, sign) for axis in range(3) for sign in (1, -1)]

_Rect = tuple[int, int, int, int]  # v0, v1, u0, u1 (exclusive ends)


class Planar(Protocol):
    """Anything with a planar pose (``shared.messages.Pose2D``, ``world.Pose``)."""

    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def yaw(self) -> float: ...


def shade(colour: Colour, normal: np.ndarray) -> tuple[int, int, int]:
    """Return the colour a surface with this world normal is drawn in."""
    light = _AMBIENT + sum(k * max(0.0, float(normal @ d)) for k, d in _LIGHTS)
    r, g, b = (min(255, int(c * light + 0.5)) for c in colour)
    return r, g, b


class _Surfaces:
    """Surface ids being handed out: the shaded colour and the instance of each."""

    def __init__(self, start: int = 0) -> None:
        self.start = start
        self.colours: list[tuple[int, int, int]] = []
        self.instances: list[int] = []

    def add(self, colour: Colour, instance: int, normals: Sequence[np.ndarray] | None) -> int:
        """Register surfaces (one per normal, or one unshaded) and return the first id."""
        first = self.start + len(self.colours)
        shaded = [colour] if normals is None else [shade(colour, n) for n in normals]
        self.colours.extend(shaded)
        self.instances.extend([instance] * len(shaded))
        return first


class _View:
    """One frame being drawn: the camera, the rays, the depth and surface-id buffers."""

    def __init__(self, renderer: Renderer, camera_to_map: np.ndarray) -> None:
        self.rot = camera_to_map[:3, :3].astype(np.float64)
        self.origin = camera_to_map[:3, 3].astype(np.float64)
        self.fx, self.fy, self.cx, self.cy = renderer.fx, renderer.fy, renderer.cx, renderer.cy
        self.width, self.height = renderer.width, renderer.height
        rot32 = self.rot.astype(np.float32)
        # World direction of every pixel's ray, scaled so that its optical-axis component is 1.
        self.d = tuple(
            rot32[i, 0] * renderer.ray_x + rot32[i, 1] * renderer.ray_y + rot32[i, 2]
            for i in range(3)
        )
        shape = (self.height, self.width)
        self.depth = np.full(shape, np.inf, dtype=np.float32)
        self.sid = np.zeros(shape, dtype=np.int32)
        self.touched: dict[int, list[int]] = {}
        """Per instance: the union of the rectangles it drew into."""

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """Return world points (…, 3) in the optical frame."""
        local: np.ndarray = (points - self.origin) @ self.rot
        return local

    def rect(self, local: np.ndarray) -> _Rect | None:
        """Return the pixel rectangle the convex hull of optical-frame points covers, clipped."""
        z = local[:, 2]
        front = z > _Z_NEAR
        if not front.all():
            if not front.any():
                return None
            # The hull's part in front of the near plane: the front points and where segments
            # between a front and a back point cross the plane (inside the hull: convexity).
            f, b = local[front], local[~front]
            s = (_Z_NEAR - b[None, :, 2]) / (f[:, None, 2] - b[None, :, 2])
            crossing = b[None, :, :] + s[:, :, None] * (f[:, None, :] - b[None, :, :])
            local = np.vstack([f, crossing.reshape(-1, 3)])
        return self._rect_of(local)

    def _rect_of(self, local: np.ndarray) -> _Rect | None:
        u = self.fx * local[:, 0] / local[:, 2] + self.cx
        v = self.fy * local[:, 1] / local[:, 2] + self.cy
        u0, u1 = max(0, math.floor(u.min())), min(self.width, math.ceil(u.max()) + 1)
        v0, v1 = max(0, math.floor(v.min())), min(self.height, math.ceil(v.max()) + 1)
        if u0 >= u1 or v0 >= v1:
            return None
        return v0, v1, u0, u1

    def rays(self, rect: _Rect) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the ray directions inside a rectangle."""
        v0, v1, u0, u1 = rect
        dx, dy, dz = self.d
        return dx[v0:v1, u0:u1], dy[v0:v1, u0:u1], dz[v0:v1, u0:u1]

    def hidden(self, rect: _Rect, z_min: float) -> bool:
        """Tell whether everything drawn in ``rect`` is nearer than ``z_min``."""
        v0, v1, u0, u1 = rect
        return bool(z_min >= self.depth[v0:v1, u0:u1].max())

    def write(
        self, rect: _Rect, t: np.ndarray, hit: np.ndarray, sid: int | np.ndarray, instance: int
    ) -> None:
        """Keep the hits in ``rect`` that are nearer than what is drawn there."""
        v0, v1, u0, u1 = rect
        depth = self.depth[v0:v1, u0:u1]
        hit &= t < depth
        np.copyto(depth, t, where=hit)
        np.copyto(self.sid[v0:v1, u0:u1], sid, where=hit)
        union = self.touched.get(instance)
        if union is None:
            self.touched[instance] = [v0, v1, u0, u1]
        else:
            union[0], union[1] = min(union[0], v0), max(union[1], v1)
            union[2], union[3] = min(union[2], u0), max(union[3], u1)


class _Primitive(Protocol):
    @property
    def instance(self) -> int: ...

    def corners(self) -> np.ndarray: ...

    def draw(self, view: _View, local: np.ndarray) -> None: ...


class _Box:
    """A box yawed about z; drawn face by face (only the faces that look at the camera)."""

    def __init__(
        self,
        surfaces: _Surfaces,
        instance: int,
        colour: Colour,
        centre: tuple[float, float, float],
        half: tuple[float, float, float],
        yaw: float,
    ) -> None:
        # A yaw within 1e-6 rad of a multiple of 90° (YAML's 3.14159265) becomes 0 with swapped
        # extents: the axis-aligned case needs no rotation of the rays.
        quarter = round(yaw / (math.pi / 2))
        if abs(yaw - quarter * math.pi / 2) < 1e-6:
            yaw = 0.0
            if quarter % 2:
                half = (half[1], half[0], half[2])
        self.instance = instance
        self.centre = centre
        self.half = half
        self.cos, self.sin = math.cos(yaw), math.sin(yaw)
        c, s = self.cos, self.sin
        axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        normals = [sign * axes[axis] for axis, sign in _BOX_FACE_ORDER]
        self.sid = surfaces.add(colour, instance, normals)
        signs = np.array([[1 if i & (1 << k) else -1 for k in range(3)] for i in range(8)])
        self._corners: np.ndarray = np.asarray(centre) + (signs * np.asarray(half)) @ axes

    def corners(self) -> np.ndarray:
        return self._corners

    def draw(self, view: _View, local: np.ndarray) -> None:
        c, s = self.cos, self.sin
        px, py, pz = (float(view.origin[k]) - self.centre[k] for k in range(3))
        lo = (c * px + s * py, -s * px + c * py, pz)
        for face, (axis, sign) in enumerate(_BOX_FACE_ORDER):
            if sign * lo[axis] <= self.half[axis]:
                continue  # the camera is behind this face's plane: it cannot be seen
            rect = view.rect(local[_BOX_FACES[axis, sign]])
            if rect is None:
                continue
            dx, dy, dz = view.rays(rect)
            ld = (dx, dy, dz) if s == 0.0 else (c * dx + s * dy, -s * dx + c * dy, dz)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (sign * self.half[axis] - lo[axis]) / ld[axis]
                hit = t > _T_MIN
                for other in (a for a in range(3) if a != axis):
                    q = t * ld[other]
                    hit &= q >= -self.half[other] - lo[other]
                    hit &= q <= self.half[other] - lo[other]
            view.write(rect, t, hit, self.sid + face, self.instance)


class _Cylinder:
    """An upright cylinder; its side is shaded in facets, its caps flat."""

    def __init__(
        self,
        surfaces: _Surfaces,
        instance: int,
        colour: Colour,
        x: float,
        y: float,
        z0: float,
        z1: float,
        radius: float,
    ) -> None:
        self.instance = instance
        self.x, self.y, self.z0, self.z1, self.radius = x, y, z0, z1, radius
        step = 2 * math.pi / _CYLINDER_FACETS
        side = [
            np.array([math.cos(-math.pi + (k + 0.5) * step), math.sin(-math.pi + (k + 0.5) * step)])
            for k in range(_CYLINDER_FACETS)
        ]
        self.side_sid = surfaces.add(colour, instance, [np.array([n[0], n[1], 0.0]) for n in side])
        self.top_sid = surfaces.add(colour, instance, [np.array([0.0, 0.0, 1.0])])
        self.bottom_sid = surfaces.add(colour, instance, [np.array([0.0, 0.0, -1.0])])
        r = radius
        self._corners = np.array(
            [
                (x + (r if i & 1 else -r), y + (r if i & 2 else -r), z1 if i & 4 else z0)
                for i in range(8)
            ]
        )

    def corners(self) -> np.ndarray:
        return self._corners

    def draw(self, view: _View, local: np.ndarray) -> None:
        ox, oy, oz = (float(v) for v in view.origin)
        px, py = ox - self.x, oy - self.y
        r2 = self.radius * self.radius
        outside = px * px + py * py - r2
        if outside > 0.0:
            rect = view.rect(local)
            if rect is not None:
                dx, dy, dz = view.rays(rect)
                a = dx * dx + dy * dy
                b = px * dx + py * dy
                disc = b * b - a * outside
                with np.errstate(invalid="ignore", divide="ignore"):
                    t = (-b - np.sqrt(disc)) / a
                    z = oz + t * dz
                    hit = (t > _T_MIN) & (z >= self.z0) & (z <= self.z1)
                    if hit.any():
                        angle = np.arctan2(py + t * dy, px + t * dx)
                        facet = (angle + np.pi) * (_CYLINDER_FACETS / (2 * np.pi))
                        index = np.clip(facet, 0, _CYLINDER_FACETS - 1).astype(np.int32)
                        view.write(rect, t, hit, self.side_sid + index, self.instance)
        for plane, sid, faces_camera in (
            (self.z1, self.top_sid, oz > self.z1),
            (self.z0, self.bottom_sid, oz < self.z0),
        ):
            if not faces_camera:
                continue
            cap = local[[4, 5, 6, 7]] if plane == self.z1 else local[[0, 1, 2, 3]]
            rect = view.rect(cap)
            if rect is None:
                continue
            dx, dy, dz = view.rays(rect)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (plane - oz) / dz
                hx, hy = px + t * dx, py + t * dy
                hit = (t > _T_MIN) & (hx * hx + hy * hy <= r2)
            view.write(rect, t, hit, sid, self.instance)


class _Sphere:
    """A sphere, shaded in latitude × longitude facets."""

    def __init__(
        self,
        surfaces: _Surfaces,
        instance: int,
        colour: Colour,
        centre: tuple[float, float, float],
        radius: float,
    ) -> None:
        self.instance = instance
        self.centre, self.radius = centre, radius
        normals = []
        for lat in range(_SPHERE_LAT):
            el = -math.pi / 2 + (lat + 0.5) * math.pi / _SPHERE_LAT
            for lon in range(_SPHERE_LON):
                az = -math.pi + (lon + 0.5) * 2 * math.pi / _SPHERE_LON
                ce = math.cos(el)
                normals.append(np.array([ce * math.cos(az), ce * math.sin(az), math.sin(el)]))
        self.sid = surfaces.add(colour, instance, normals)
        r = radius
        self._corners = np.array(
            [tuple(centre[k] + (r if i & (1 << k) else -r) for k in range(3)) for i in range(8)]
        )

    def corners(self) -> np.ndarray:
        return self._corners

    def draw(self, view: _View, local: np.ndarray) -> None:
        px, py, pz = (float(view.origin[k]) - self.centre[k] for k in range(3))
        outside = px * px + py * py + pz * pz - self.radius * self.radius
        if outside <= 0.0:
            return  # the camera is inside the sphere
        rect = view.rect(local)
        if rect is None:
            return
        dx, dy, dz = view.rays(rect)
        a = dx * dx + dy * dy + dz * dz
        b = px * dx + py * dy + pz * dz
        disc = b * b - a * outside
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / a
            hit = t > _T_MIN
            if not hit.any():
                return
            nz = np.clip((pz + t * dz) / self.radius, -1.0, 1.0)
            lat = (np.arcsin(nz) + np.pi / 2) * (_SPHERE_LAT / np.pi)
            lon = (np.arctan2(py + t * dy, px + t * dx) + np.pi) * (_SPHERE_LON / (2 * np.pi))
            facet = np.clip(lat, 0, _SPHERE_LAT - 1).astype(np.int32) * _SPHERE_LON
            facet += np.clip(lon, 0, _SPHERE_LON - 1).astype(np.int32)
        view.write(rect, t, hit, self.sid + facet, self.instance)


def _part_primitive(
    surfaces: _Surfaces,
    instance: int,
    colour: Colour,
    part: BoxPart | CylinderPart | SpherePart,
    ox: float,
    oy: float,
    oyaw: float,
) -> _Primitive:
    c, s = math.cos(oyaw), math.sin(oyaw)
    x, y = ox + c * part.x - s * part.y, oy + s * part.x + c * part.y
    if isinstance(part, BoxPart):
        sx, sy, sz = part.size
        return _Box(
            surfaces,
            instance,
            colour,
            (x, y, part.z + sz / 2),
            (sx / 2, sy / 2, sz / 2),
            oyaw + part.yaw,
        )
    if isinstance(part, CylinderPart):
        return _Cylinder(
            surfaces, instance, colour, x, y, part.z, part.z + part.height, part.radius
        )
    return _Sphere(surfaces, instance, colour, (x, y, part.z + part.radius), part.radius)


def _wall_primitive(surfaces: _Surfaces, instance: int, wall: Wall) -> _Box:
    (x0, y0), (x1, y1) = wall.start, wall.end
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, wall.height / 2)
    half = (wall.length / 2, wall.thickness / 2, wall.height / 2)
    return _Box(surfaces, instance, wall.colour, centre, half, math.atan2(y1 - y0, x1 - x0))


def _ceiling_primitive(surfaces: _Surfaces, instance: int, ceiling: Ceiling) -> _Box:
    (x0, y0), (x1, y1) = ceiling.min, ceiling.max
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, ceiling.height + _CEILING_THICKNESS / 2)
    half = ((x1 - x0) / 2, (y1 - y0) / 2, _CEILING_THICKNESS / 2)
    return _Box(surfaces, instance, ceiling.colour, centre, half, 0.0)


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
        self._columns = np.arange(self.width, dtype=np.float32)[None, :]
        noise_seed = cam.noise.seed if cam.noise is not None else 0
        self._rng = np.random.default_rng(noise_seed if seed is None else seed)
        # Drawing 300 000 normals costs ~8 ms a frame; a frame takes its i.i.d. normals from a
        # table of several frames' worth at a random offset instead (~1 ms).
        self._normals = (
            self._rng.standard_normal(
                _NORMAL_TABLE_FRAMES * self.width * self.height, dtype=np.float32
            )
            if cam.noise is not None and cam.noise.sigma_c > 0.0
            else np.zeros(0, dtype=np.float32)
        )
        self.labels: dict[int, str] = {}
        """Label of every object instance id (other robots: ``robot_label``)."""
        surfaces = _Surfaces()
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
        self._primitives: list[_Primitive] = []
        next_id = FLOOR_ID + 1
        for wall in world.walls:
            self._primitives.append(_wall_primitive(surfaces, next_id, wall))
            next_id += 1
        if world.ceiling is not None:
            self._primitives.append(_ceiling_primitive(surfaces, next_id, world.ceiling))
            next_id += 1
        for obj in world.objects:
            self.labels[next_id] = obj.label
            for part in obj.parts:
                self._primitives.append(
                    _part_primitive(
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
        view = _View(self, camera_to_map)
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
            dynamic = _Surfaces(start=len(self._palette))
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

    def _robots(self, surfaces: _Surfaces, others: Sequence[Planar]) -> list[_Primitive]:
        body = self.world.robot
        return [
            _part_primitive(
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

    def _draw(self, view: _View, primitives: list[_Primitive], corners: np.ndarray) -> None:
        if not primitives:
            return
        local = view.to_camera(corners)  # (P, 8, 3)
        z = local[:, :, 2]
        in_front = z > _Z_NEAR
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
            if rect is None or view.hidden(rect, max(float(z[k].min()), _Z_NEAR)):
                continue
            primitives[k].draw(view, local[k])

    def _floor(self, view: _View) -> None:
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
        view: _View,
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

    def _sensor_depth(self, z: np.ndarray) -> np.ndarray:
        """Turn exact depth (inf = no hit) into what the camera reports (0 = invalid)."""
        cam = self.world.camera
        lo, hi = cam.depth.min, cam.depth.max
        out = np.where((z >= lo) & (z <= hi), z, np.float32(0.0))
        noise = cam.noise
        if noise is None:
            return out
        rng = self._rng
        if noise.sigma_c > 0.0:
            offset = int(rng.integers(0, self._normals.size - out.size + 1))
            normals = self._normals[offset : offset + out.size].reshape(out.shape)
            out += normals * (noise.sigma_c * out * out)
            out[(out < lo) | (out > hi)] = 0.0
        finite = np.minimum(z, np.float32(_FAR))
        drop = np.zeros(out.shape, dtype=bool)
        if noise.baseline > 0.0:
            # Seen from the second imager (baseline to the right) a nearer surface shifts
            # further left and hides the pixels it lands on: u is hidden when some u' > u has
            # disparity(u') − u' ≥ disparity(u) − u (+ a margin).
            g = (self.fx * noise.baseline) / finite - self._columns
            ahead = np.maximum.accumulate(g[:, ::-1], axis=1)[:, ::-1]
            drop[:, :-1] = ahead[:, 1:] > g[:, :-1] + _SHADOW_MARGIN_PX
        if noise.edge_dropout > 0.0:
            inner = drop[1:-1, 1:-1]  # the image border has no full 3×3 neighbourhood
            edges = np.flatnonzero(_max3(finite) > (1.0 + noise.edge_jump) * _min3(finite))
            chosen = edges[rng.random(edges.size, dtype=np.float32) < noise.edge_dropout]
            rows, cols = np.divmod(chosen, inner.shape[1])
            inner[rows, cols] = True
        if noise.dropout > 0.0:
            n = int(rng.binomial(out.size, noise.dropout))
            drop.flat[rng.integers(0, out.size, n)] = True
        out[drop] = 0.0
        return out


def _max3(a: np.ndarray) -> np.ndarray:
    """Return the maximum over each inner pixel's 3×3 neighbourhood ((H − 2) × (W − 2))."""
    row = np.maximum(a[:, :-2], a[:, 1:-1])
    np.maximum(row, a[:, 2:], out=row)
    out: np.ndarray = np.maximum(row[:-2], row[1:-1])
    np.maximum(out, row[2:], out=out)
    return out


def _min3(a: np.ndarray) -> np.ndarray:
    """Return the minimum over each inner pixel's 3×3 neighbourhood ((H − 2) × (W − 2))."""
    row = np.minimum(a[:, :-2], a[:, 1:-1])
    np.minimum(row, a[:, 2:], out=row)
    out: np.ndarray = np.minimum(row[:-2], row[1:-1])
    np.minimum(out, row[2:], out=out)
    return out
