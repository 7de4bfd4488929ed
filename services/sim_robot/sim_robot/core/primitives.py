"""The primitives the ray caster draws, and the frame buffers they draw into.

A yawed box (walls and the ceiling are boxes too), an upright cylinder and a sphere, each with
its corners (for culling) and a ``draw`` that intersects the rays of its projected rectangle
and keeps the nearer hits in a :class:`View`. Every flat face, cylinder facet and sphere facet
is a surface with a precomputed shaded colour (:func:`shade`) handed out by :class:`Surfaces`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from sim_robot.core.world import BoxPart, Ceiling, Colour, CylinderPart, SpherePart, Wall

Z_NEAR = 1e-2  # near plane for projecting bounding boxes
_T_MIN = 1e-4  # ignore hits at the ray origin
_CEILING_THICKNESS = 0.05
_CYLINDER_FACETS = 24
_SPHERE_LON, _SPHERE_LAT = 16, 8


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

Rect = tuple[int, int, int, int]  # v0, v1, u0, u1 (exclusive ends)


class Optics(Protocol):
    """A pinhole camera's intrinsics, image size and per-pixel ray offsets (the renderer)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    ray_x: np.ndarray
    ray_y: np.ndarray


def shade(colour: Colour, normal: np.ndarray) -> tuple[int, int, int]:
    """Return the colour a surface with this world normal is drawn in."""
    light = _AMBIENT + sum(k * max(0.0, float(normal @ d)) for k, d in _LIGHTS)
    r, g, b = (min(255, int(c * light + 0.5)) for c in colour)
    return r, g, b


class Surfaces:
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


class View:
    """One frame being drawn: the camera, the rays, the depth and surface-id buffers."""

    def __init__(self, renderer: Optics, camera_to_map: np.ndarray) -> None:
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

    def rect(self, local: np.ndarray) -> Rect | None:
        """Return the pixel rectangle the convex hull of optical-frame points covers, clipped."""
        z = local[:, 2]
        front = z > Z_NEAR
        if not front.all():
            if not front.any():
                return None
            # The hull's part in front of the near plane: the front points and where segments
            # between a front and a back point cross the plane (inside the hull: convexity).
            f, b = local[front], local[~front]
            s = (Z_NEAR - b[None, :, 2]) / (f[:, None, 2] - b[None, :, 2])
            crossing = b[None, :, :] + s[:, :, None] * (f[:, None, :] - b[None, :, :])
            local = np.vstack([f, crossing.reshape(-1, 3)])
        return self._rect_of(local)

    def _rect_of(self, local: np.ndarray) -> Rect | None:
        u = self.fx * local[:, 0] / local[:, 2] + self.cx
        v = self.fy * local[:, 1] / local[:, 2] + self.cy
        u0, u1 = max(0, math.floor(u.min())), min(self.width, math.ceil(u.max()) + 1)
        v0, v1 = max(0, math.floor(v.min())), min(self.height, math.ceil(v.max()) + 1)
        if u0 >= u1 or v0 >= v1:
            return None
        return v0, v1, u0, u1

    def rays(self, rect: Rect) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the ray directions inside a rectangle."""
        v0, v1, u0, u1 = rect
        dx, dy, dz = self.d
        return dx[v0:v1, u0:u1], dy[v0:v1, u0:u1], dz[v0:v1, u0:u1]

    def hidden(self, rect: Rect, z_min: float) -> bool:
        """Tell whether everything drawn in ``rect`` is nearer than ``z_min``."""
        v0, v1, u0, u1 = rect
        return bool(z_min >= self.depth[v0:v1, u0:u1].max())

    def write(
        self, rect: Rect, t: np.ndarray, hit: np.ndarray, sid: int | np.ndarray, instance: int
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


class Primitive(Protocol):
    @property
    def instance(self) -> int: ...

    def corners(self) -> np.ndarray: ...

    def draw(self, view: View, local: np.ndarray) -> None: ...


class Box:
    """A box yawed about z; drawn face by face (only the faces that look at the camera)."""

    def __init__(
        self,
        surfaces: Surfaces,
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

    def draw(self, view: View, local: np.ndarray) -> None:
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


class Cylinder:
    """An upright cylinder; its side is shaded in facets, its caps flat."""

    def __init__(
        self,
        surfaces: Surfaces,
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

    def draw(self, view: View, local: np.ndarray) -> None:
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


class Sphere:
    """A sphere, shaded in latitude × longitude facets."""

    def __init__(
        self,
        surfaces: Surfaces,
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

    def draw(self, view: View, local: np.ndarray) -> None:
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


def part_primitive(
    surfaces: Surfaces,
    instance: int,
    colour: Colour,
    part: BoxPart | CylinderPart | SpherePart,
    ox: float,
    oy: float,
    oyaw: float,
) -> Primitive:
    c, s = math.cos(oyaw), math.sin(oyaw)
    x, y = ox + c * part.x - s * part.y, oy + s * part.x + c * part.y
    if isinstance(part, BoxPart):
        sx, sy, sz = part.size
        return Box(
            surfaces,
            instance,
            colour,
            (x, y, part.z + sz / 2),
            (sx / 2, sy / 2, sz / 2),
            oyaw + part.yaw,
        )
    if isinstance(part, CylinderPart):
        return Cylinder(surfaces, instance, colour, x, y, part.z, part.z + part.height, part.radius)
    return Sphere(surfaces, instance, colour, (x, y, part.z + part.radius), part.radius)


def wall_primitive(surfaces: Surfaces, instance: int, wall: Wall) -> Box:
    (x0, y0), (x1, y1) = wall.start, wall.end
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, wall.height / 2)
    half = (wall.length / 2, wall.thickness / 2, wall.height / 2)
    return Box(surfaces, instance, wall.colour, centre, half, math.atan2(y1 - y0, x1 - x0))


def ceiling_primitive(surfaces: Surfaces, instance: int, ceiling: Ceiling) -> Box:
    (x0, y0), (x1, y1) = ceiling.min, ceiling.max
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, ceiling.height + _CEILING_THICKNESS / 2)
    half = ((x1 - x0) / 2, (y1 - y0) / 2, _CEILING_THICKNESS / 2)
    return Box(surfaces, instance, ceiling.colour, centre, half, 0.0)
