"""Rigid transforms and a TF buffer that looks up chains at a given time.

Frames form a tree: each child frame has one parent edge, either *static* (``/tf_static``, one
transform for all time) or *dynamic* (``/tf``, a bounded, time-sorted history). A lookup of
``target <- source`` at time ``t`` evaluates every edge on the path through their lowest common
ancestor at ``t`` — interpolating translation linearly and rotation by slerp between the two
neighbouring samples — and composes them. Quaternions are ``(x, y, z, w)``.
"""

from __future__ import annotations

import bisect
import math
import threading
from dataclasses import dataclass, field

from shared.messages import Point3, Quaternion, Transform

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class TfError(LookupError):
    """A transform cannot be looked up (unknown frame, disconnected trees, no data at the time)."""


# ---------------------------------------------------------------- quaternion math


def quat_normalize(q: Quat) -> Quat:
    """Return ``q`` scaled to unit length (raises ``ValueError`` on a zero or non-finite one)."""
    norm = math.sqrt(sum(c * c for c in q))
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"not a rotation quaternion: {q}")
    x, y, z, w = (c / norm for c in q)
    return (x, y, z, w)


def quat_multiply(a: Quat, b: Quat) -> Quat:
    """Return the Hamilton product ``a ⊗ b`` (rotate by ``b``, then by ``a``)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_conjugate(q: Quat) -> Quat:
    """Return the inverse rotation of a unit quaternion."""
    return (-q[0], -q[1], -q[2], q[3])


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate vector ``v`` by unit quaternion ``q``."""
    x, y, z, _ = quat_multiply(quat_multiply(q, (v[0], v[1], v[2], 0.0)), quat_conjugate(q))
    return (x, y, z)


def slerp(a: Quat, b: Quat, s: float) -> Quat:
    """Interpolate unit quaternions along the shorter arc (``s`` = 0 gives ``a``, 1 gives ``b``)."""
    dot = sum(p * q for p, q in zip(a, b, strict=True))
    if dot < 0.0:  # q and -q are the same rotation: take the short way round
        b = (-b[0], -b[1], -b[2], -b[3])
        dot = -dot
    if dot > 0.9995:  # nearly parallel: sin(theta) ~ 0, a normalized lerp is exact enough
        x, y, z, w = (p + s * (q - p) for p, q in zip(a, b, strict=True))
        return quat_normalize((x, y, z, w))
    theta = math.acos(dot)
    wa = math.sin((1.0 - s) * theta) / math.sin(theta)
    wb = math.sin(s * theta) / math.sin(theta)
    x, y, z, w = (wa * p + wb * q for p, q in zip(a, b, strict=True))
    return (x, y, z, w)


# ---------------------------------------------------------------- rigid transforms


@dataclass(frozen=True)
class RigidTransform:
    """``p_parent = R · p_child + t`` with R as a unit quaternion."""

    translation: Vec3 = (0.0, 0.0, 0.0)
    rotation: Quat = (0.0, 0.0, 0.0, 1.0)

    @classmethod
    def from_message(cls, transform: Transform) -> RigidTransform:
        """Build from a message transform, normalizing its rotation (``ValueError`` if invalid)."""
        t, r = transform.translation, transform.rotation
        return cls.from_parts((t.x, t.y, t.z), (r.x, r.y, r.z, r.w))

    @classmethod
    def from_parts(cls, translation: Vec3, rotation: Quat) -> RigidTransform:
        """Build from a translation and a rotation, normalized (``ValueError`` if invalid)."""
        if not all(math.isfinite(c) for c in translation):
            raise ValueError(f"not a finite translation: {translation}")
        return cls(translation, quat_normalize(rotation))

    def to_message(self, parent_frame: str, child_frame: str) -> Transform:
        """Return this transform as ``parent_frame <- child_frame``."""
        x, y, z = self.translation
        qx, qy, qz, qw = self.rotation
        return Transform(
            parent_frame=parent_frame,
            child_frame=child_frame,
            translation=Point3(x=x, y=y, z=z),
            rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
        )

    def compose(self, other: RigidTransform) -> RigidTransform:
        """Return ``self ∘ other``: ``(A <- B).compose(B <- C)`` is ``A <- C``."""
        rotated = quat_rotate(self.rotation, other.translation)
        x, y, z = (a + b for a, b in zip(self.translation, rotated, strict=True))
        return RigidTransform(
            (x, y, z), quat_normalize(quat_multiply(self.rotation, other.rotation))
        )

    def inverse(self) -> RigidTransform:
        """Return the transform the other way round (``B <- A`` from ``A <- B``)."""
        inv = quat_conjugate(self.rotation)
        x, y, z = quat_rotate(inv, self.translation)
        return RigidTransform((-x, -y, -z), inv)

    def apply(self, point: Vec3) -> Vec3:
        """Map a point from the child frame into the parent frame."""
        rotated = quat_rotate(self.rotation, point)
        x, y, z = (a + b for a, b in zip(rotated, self.translation, strict=True))
        return (x, y, z)


def interpolate(a: RigidTransform, b: RigidTransform, s: float) -> RigidTransform:
    """Blend two transforms: linear in translation, slerp in rotation."""
    x, y, z = (p + s * (q - p) for p, q in zip(a.translation, b.translation, strict=True))
    return RigidTransform((x, y, z), slerp(a.rotation, b.rotation, s))


# ---------------------------------------------------------------- buffer


@dataclass
class _Edge:
    parent: str
    static: bool
    samples: list[tuple[float, RigidTransform]] = field(default_factory=list)


def _stamp(sample: tuple[float, RigidTransform]) -> float:
    return sample[0]


class TfBuffer:
    """Transforms received from ``/tf`` and ``/tf_static``, looked up as chains at a time.

    ``tolerance_s`` is how far a lookup time may lie before the oldest or after the newest
    sample of a dynamic edge; within it the nearest sample is held (never extrapolated),
    beyond it the lookup fails with a :class:`TfError` that says which: the transform is too
    old for the time (its newest sample is older by more than the tolerance), or the time is
    too old for the buffer (before the ``history_s`` kept, or before the first sample).
    ``history_s`` bounds each dynamic edge's history.
    """

    def __init__(self, *, history_s: float = 10.0, tolerance_s: float = 0.2) -> None:
        self.history_s = history_s
        self.tolerance_s = tolerance_s
        self._edges: dict[str, _Edge] = {}
        self._lock = threading.Lock()

    def add(self, stamp: float, transform: Transform, *, static: bool) -> None:
        """Store ``parent <- child`` (raises ``ValueError`` on a degenerate transform)."""
        t, r = transform.translation, transform.rotation
        self.add_parts(
            stamp,
            transform.parent_frame,
            transform.child_frame,
            (t.x, t.y, t.z),
            (r.x, r.y, r.z, r.w),
            static=static,
        )

    def add_parts(
        self,
        stamp: float,
        parent: str,
        child: str,
        translation: Vec3,
        rotation: Quat,
        *,
        static: bool,
    ) -> None:
        """Store ``parent <- child`` given as plain numbers (``ValueError`` if degenerate)."""
        if not parent or not child or parent == child:
            raise ValueError(f"not a transform between two frames: {parent!r} <- {child!r}")
        rigid = RigidTransform.from_parts(translation, rotation)
        with self._lock:
            edge = self._edges.get(child)
            if edge is None or edge.parent != parent or edge.static != static:
                # A re-parented frame (or one that changed topic) starts a fresh history.
                edge = _Edge(parent=parent, static=static)
                self._edges[child] = edge
            if static:
                edge.samples = [(stamp, rigid)]
                return
            samples = edge.samples
            index = bisect.bisect_left(samples, stamp, key=_stamp)
            if index < len(samples) and samples[index][0] == stamp:
                samples[index] = (stamp, rigid)
            else:
                samples.insert(index, (stamp, rigid))
            horizon = samples[-1][0] - self.history_s
            drop = bisect.bisect_left(samples, horizon, key=_stamp)
            if drop:
                del samples[:drop]

    def lookup(self, target: str, source: str, at: float | None = None) -> RigidTransform:
        """Return ``target <- source`` at time ``at`` (the newest data when ``None``)."""
        with self._lock:
            known = set(self._edges) | {edge.parent for edge in self._edges.values()}
            for frame in (target, source):
                if frame not in known:
                    names = ", ".join(sorted(known)) or "none yet"
                    raise TfError(f"unknown frame {frame!r} (known frames: {names})")
            if target == source:
                return RigidTransform()
            source_chain = self._chain(source)
            target_chain = self._chain(target)
            in_target = set(target_chain)
            common = next((frame for frame in source_chain if frame in in_target), None)
            if common is None:
                raise TfError(
                    f"{target!r} and {source!r} are not connected "
                    f"(their roots are {target_chain[-1]!r} and {source_chain[-1]!r})"
                )
            from_source = self._to_ancestor(source_chain, common, at)
            from_target = self._to_ancestor(target_chain, common, at)
        result = from_target.inverse().compose(from_source)
        if not all(math.isfinite(c) for c in result.translation):
            # Each offset was finite, their sum overflowed: JSON would carry it as null.
            raise TfError(
                f"{target!r} <- {source!r} is out of range: its transforms add up to "
                f"{result.translation}"
            )
        return result

    def lookup_message(self, target: str, source: str, at: float | None = None) -> Transform:
        """Return ``target <- source`` at ``at`` as a message transform."""
        return self.lookup(target, source, at).to_message(target, source)

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        seen = {frame}
        while (edge := self._edges.get(chain[-1])) is not None:
            if edge.parent in seen:
                raise TfError(f"the TF tree has a loop through {edge.parent!r}")
            chain.append(edge.parent)
            seen.add(edge.parent)
        return chain

    def _to_ancestor(self, chain: list[str], ancestor: str, at: float | None) -> RigidTransform:
        result = RigidTransform()
        for child in chain[: chain.index(ancestor)]:
            result = self._edge_at(child, at).compose(result)
        return result

    def _edge_at(self, child: str, at: float | None) -> RigidTransform:
        edge = self._edges[child]
        samples = edge.samples
        if edge.static or at is None:
            return samples[-1][1]
        name = f"{edge.parent} <- {child}"
        if not math.isfinite(at):
            raise TfError(f"no {name} transform at time {at}: not a time")
        index = bisect.bisect_left(samples, at, key=_stamp)
        if index == len(samples):
            newest, transform = samples[-1]
            if at - newest > self.tolerance_s:
                # The transform is too old for the stamp: /tf stopped, lags, or runs on another
                # clock than the images.
                raise TfError(
                    f"no {name} transform at {at:.3f}: its newest sample is {at - newest:.3f} s "
                    f"older, beyond the {self.tolerance_s:g} s tolerance (is /tf still "
                    "published, on the same clock as the images?)"
                )
            return transform
        stamp, transform = samples[index]
        if stamp == at:
            return transform
        if index == 0:
            if stamp - at > self.tolerance_s:
                # The stamp is too old for the buffer: before its history, or before TF began.
                span = samples[-1][0] - stamp
                where = (
                    f"older than the {self.history_s:g} s of history kept"
                    if span >= self.history_s - self.tolerance_s
                    else "before the first sample received"
                )
                raise TfError(
                    f"no {name} transform at {at:.3f}: the time is {where}, the oldest sample "
                    f"is {stamp - at:.3f} s later"
                )
            return transform
        before, earlier = samples[index - 1]
        return interpolate(earlier, transform, (at - before) / (stamp - before))
