"""Property tests: whatever the depth, box, intrinsics, transform or map, both methods give a
finite, JSON-safe goal or a GroundingError — never another exception, never a NaN."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from grounding.core import (
    DEFAULT_WINDOW_RADIUS,
    FreeSpace,
    GroundingError,
    GroundingParameters,
    estimate_goal,
)
from grounding.core.robust import medians
from shared.geometry import box_region
from shared.messages import (
    BBox,
    CameraIntrinsics,
    ErrorCode,
    GoalEstimate,
    GoalQuery,
    GroundingMethod,
    Point3,
    Quaternion,
    Transform,
    decode,
    encode,
)

OPTICAL = "camera_color_optical_frame"
METHODS = [GroundingMethod.PAPER, GroundingMethod.ROBUST]
EXAMPLES = settings(deadline=None, max_examples=100)

# Depths a sensor or a broken driver may send: holes of every kind, extremes, ordinary values.
special_depths = st.sampled_from(
    [0.0, math.nan, math.inf, -math.inf, -1.0, 1e-38, 1e-3, 0.3, 1.0, 2.5, 5.0, 18.0, 1e4, 3e38]
)
depth_values = st.one_of(special_depths, st.floats(width=32, allow_nan=True, allow_infinity=True))
any_float = st.floats(allow_nan=True, allow_infinity=True)
positive = st.one_of(
    st.floats(min_value=1e-300, max_value=1e300), st.sampled_from([5e-324, math.inf, 1e308])
)


def unit_quaternions() -> st.SearchStrategy[Quaternion]:
    """Rotations of any attitude (normalised by the estimators)."""
    unit = st.floats(-1.0, 1.0)
    return st.builds(Quaternion, x=unit, y=unit, z=unit, w=unit).map(
        lambda q: q if q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w > 1e-6 else Quaternion()
    )


@st.composite
def scenes(draw: st.DrawFn, *, hostile: bool) -> tuple[np.ndarray, GoalQuery]:
    """A depth image and a query with a box anywhere near it (inside, on the borders, outside).

    ``hostile``: intrinsics, frames, transforms and δ are arbitrary too (mostly invalid);
    otherwise they are valid and only the depth and the box are messy.
    """
    height = draw(st.integers(1, 18))
    width = draw(st.integers(1, 24))
    values = (
        depth_values if hostile else st.one_of(st.floats(0.125, 30.0, width=32), special_depths)
    )
    depth = draw(
        st.one_of(
            hnp.arrays(np.float32, (height, width), elements=values),
            values.map(lambda v: np.full((height, width), v, dtype=np.float32)),
        )
    )
    edges_x = st.one_of(
        st.floats(-2.0 * width, 3.0 * width), st.sampled_from([0.0, float(width), width - 1.0])
    )
    edges_y = st.one_of(
        st.floats(-2.0 * height, 3.0 * height), st.sampled_from([0.0, float(height), height - 1.0])
    )
    if not hostile:
        edges_x = st.one_of(edges_x, st.floats(0.0, float(width)))
        edges_y = st.one_of(edges_y, st.floats(0.0, float(height)))
    x0, y0 = draw(edges_x), draw(edges_y)
    # Boxes from a hair's width (sub-pixel) and one pixel up to several images wide.
    size = st.one_of(st.sampled_from([1e-6, 0.5, 1.0]), st.floats(1e-3, 3.0 * max(width, height)))
    bbox = BBox(x_min=x0, y_min=y0, x_max=x0 + draw(size), y_max=y0 + draw(size))
    if hostile:
        focal, centre_x, centre_y = positive, any_float, any_float
        frames = st.sampled_from([OPTICAL, "/" + OPTICAL, "base_link"])
        offset = st.one_of(st.floats(-100, 100), any_float)
        rotations = st.one_of(
            unit_quaternions(),
            st.builds(Quaternion, x=any_float, y=any_float, z=any_float, w=any_float),
        )
        standoffs = st.one_of(st.none(), st.floats(0.0, 5.0), st.just(math.inf))
    else:
        focal = st.floats(0.05 * width, 20.0 * width)
        centre_x, centre_y = st.floats(-width, 2.0 * width), st.floats(-height, 2.0 * height)
        frames = st.sampled_from([OPTICAL, "/" + OPTICAL])
        offset = st.floats(-5, 5)  # where the maps below are
        rotations = unit_quaternions()
        standoffs = st.one_of(st.none(), st.floats(0.0, 2.0))
    intrinsics = CameraIntrinsics(
        width=width,
        height=height,
        fx=draw(focal),
        fy=draw(focal),
        cx=draw(centre_x),
        cy=draw(centre_y),
    )
    transform = Transform(
        parent_frame="map",
        child_frame=draw(frames),
        translation=Point3(x=draw(offset), y=draw(offset), z=draw(st.floats(-5, 5))),
        rotation=draw(rotations),
    )
    query = GoalQuery(
        request_id="p",
        label=draw(st.sampled_from(["person", "bus stop", "thing"])),
        bbox=bbox,
        intrinsics=intrinsics,
        camera_to_map=transform,
        standoff_m=draw(standoffs),
        window_radius=draw(st.one_of(st.none(), st.integers(0, 30))),
    )
    return depth, query


@st.composite
def maps(draw: st.DrawFn) -> FreeSpace | None:
    """No map, or a small random grid, mostly around the plausible scenes' robots."""
    kind = draw(st.sampled_from(["none", "small", "wide"]))
    if kind == "none":
        return None
    if kind == "wide":
        # 240 m square of 1 m cells around the origin, random obstacles: robots and goals of
        # the plausible scenes are on it, so snapping itself runs.
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        density = draw(st.floats(0.0, 0.6))
        wide = np.where(rng.random((240, 240)) < density, 100, 0).astype(np.int8)
        return FreeSpace(
            frame_id="map",
            resolution=1.0,
            origin=(-120.0, -120.0, 0.0),
            cells=wide,
            inflation_radius_m=draw(st.floats(0.0, 1.5)),
        )
    cells = draw(
        hnp.arrays(
            np.int8,
            hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=30),
            elements=st.sampled_from([-1, 0, 0, 0, 0, 0, 0, 100]),
        )
    )
    return FreeSpace(
        frame_id="map",
        resolution=draw(st.floats(0.01, 2.0)),
        origin=(draw(st.floats(-15, 5)), draw(st.floats(-15, 5)), draw(st.floats(-0.5, 0.5))),
        cells=cells,
        inflation_radius_m=draw(st.floats(0.0, 0.5)),
    )


def finite(estimate: GoalEstimate) -> bool:
    t, g = estimate.target, estimate.goal.position
    values = [t.x, t.y, t.z, g.x, g.y, g.z, estimate.depth_m, *estimate.pixel]
    values += [estimate.standoff_m]
    values += [v for v in (estimate.goal.yaw, estimate.snapped_m) if v is not None]
    return all(math.isfinite(v) for v in values)


def goal_or_grounding_error(
    depth: np.ndarray, query: GoalQuery, free_space: FreeSpace | None = None
) -> GoalEstimate | None:
    try:
        estimate = estimate_goal(depth, query, GroundingParameters(), free_space)
    except GroundingError as exc:
        assert exc.code in (ErrorCode.INVALID_DEPTH, ErrorCode.GROUNDING_FAILED)
        assert exc.message
        event(f"error: {exc.message.split(':')[0][:40]}")
        return None
    event("goal" if estimate.snapped_m is None else "goal on a map")
    assert finite(estimate), estimate
    assert decode(GoalEstimate, encode(estimate)) == estimate
    return estimate


def check_goal_or_error(
    method: GroundingMethod, scene: tuple[np.ndarray, GoalQuery], free_space: FreeSpace | None
) -> None:
    """A goal of the asked method, checked on the map when robust has one, or a GroundingError."""
    depth, query = scene
    estimate = goal_or_grounding_error(
        depth, query.model_copy(update={"method": method}), free_space
    )
    if estimate is not None:
        assert estimate.method is method
        assert (estimate.snapped_m is not None) == (
            method is GroundingMethod.ROBUST and free_space is not None
        )


@pytest.mark.parametrize("method", METHODS)
@EXAMPLES
@given(scene=scenes(hostile=False), free_space=maps())
def test_messy_depth_and_boxes_give_a_goal_or_a_grounding_error(
    method: GroundingMethod,
    scene: tuple[np.ndarray, GoalQuery],
    free_space: FreeSpace | None,
) -> None:
    check_goal_or_error(method, scene, free_space)


@pytest.mark.parametrize("method", METHODS)
@EXAMPLES
@given(scene=scenes(hostile=True), free_space=maps())
def test_any_input_gives_a_goal_or_a_grounding_error(
    method: GroundingMethod,
    scene: tuple[np.ndarray, GoalQuery],
    free_space: FreeSpace | None,
) -> None:
    check_goal_or_error(method, scene, free_space)


@pytest.mark.parametrize("method", METHODS)
@EXAMPLES
@given(scene=scenes(hostile=True))
def test_depth_of_the_wrong_shape_is_invalid_depth(
    method: GroundingMethod, scene: tuple[np.ndarray, GoalQuery]
) -> None:
    depth, query = scene
    wrong = np.full((depth.shape[0] + 1, depth.shape[1]), 2.0, dtype=np.float32)
    with pytest.raises(GroundingError) as info:
        estimate_goal(wrong, query.model_copy(update={"method": method}), GroundingParameters())
    assert info.value.code in (ErrorCode.INVALID_DEPTH, ErrorCode.GROUNDING_FAILED)


@EXAMPLES
@given(
    depth=st.floats(0.5, 30.0),
    box=st.tuples(st.integers(0, 600), st.integers(0, 440), st.integers(1, 40), st.integers(1, 40)),
    pose=st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi, math.pi)),
    height=st.floats(0.1, 2.0),
    standoff=st.floats(0.0, 0.45),
)
def test_robust_goal_is_the_standoff_short_of_the_target_and_faces_it(
    depth: float,
    box: tuple[int, int, int, int],
    pose: tuple[float, float, float],
    height: float,
    standoff: float,
) -> None:
    # A level camera on a robot at any pose: q = yaw(ψ) ⊗ q_optical.
    x, y, yaw = pose
    c, s = math.cos(yaw / 2), math.sin(yaw / 2)
    qo = (-0.5, 0.5, -0.5, 0.5)  # (x, y, z, w) of base <- optical
    rotation = Quaternion(
        x=c * qo[0] - s * qo[1],
        y=c * qo[1] + s * qo[0],
        z=c * qo[2] + s * qo[3],
        w=c * qo[3] - s * qo[2],
    )
    u, v, w, h = box
    query = GoalQuery(
        request_id="p",
        label="thing",
        bbox=BBox(x_min=u, y_min=v, x_max=u + w, y_max=v + h),
        intrinsics=CameraIntrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5),
        camera_to_map=Transform(
            parent_frame="map",
            child_frame=OPTICAL,
            translation=Point3(x=x, y=y, z=height),
            rotation=rotation,
        ),
        standoff_m=standoff,
        method=GroundingMethod.ROBUST,
    )
    estimate = estimate_goal(np.full((480, 640), depth, np.float32), query, GroundingParameters())
    t, g = estimate.target, estimate.goal.position
    to_target = math.hypot(t.x - g.x, t.y - g.y)
    assert to_target == pytest.approx(standoff, abs=1e-9)
    assert math.hypot(t.x - x, t.y - y) == pytest.approx(
        math.hypot(g.x - x, g.y - y) + standoff, abs=1e-9
    )
    assert estimate.goal.yaw is not None
    if to_target > 1e-6:
        assert estimate.goal.yaw == pytest.approx(math.atan2(t.y - g.y, t.x - g.x), abs=1e-6)
    assert estimate.depth_m == pytest.approx(depth)


def outcome(
    depth: np.ndarray, query: GoalQuery, free_space: FreeSpace | None
) -> GoalEstimate | ErrorCode:
    try:
        return estimate_goal(depth, query, GroundingParameters(), free_space)
    except GroundingError as exc:
        return exc.code


@pytest.mark.parametrize("method", METHODS)
@EXAMPLES
@given(scene=scenes(hostile=False), free_space=maps(), extra=st.integers(0, 5))
def test_the_box_region_of_the_depth_gives_the_whole_image_estimate(
    method: GroundingMethod,
    scene: tuple[np.ndarray, GoalQuery],
    free_space: FreeSpace | None,
    extra: int,
) -> None:
    depth, query = scene
    query = query.model_copy(update={"method": method})
    k = query.intrinsics
    radius = query.window_radius if query.window_radius is not None else DEFAULT_WINDOW_RADIUS
    col0, row0, col1, row1 = box_region(query.bbox, k.width, k.height, radius + extra)
    if col0 >= col1 or row0 >= row1:
        return  # the coordinator sends the whole image then
    cropped = query.model_copy(update={"depth_offset": (col0, row0)})
    whole = outcome(depth, query, free_space)
    part = outcome(depth[row0:row1, col0:col1], cropped, free_space)
    event("error" if isinstance(whole, ErrorCode) else "estimate")
    if isinstance(whole, ErrorCode) or isinstance(part, ErrorCode):
        assert part == whole
        return
    assert part.model_dump(exclude={"target", "goal", "pixel"}) == pytest.approx(
        whole.model_dump(exclude={"target", "goal", "pixel"})
    )
    for a, b in ((part.target, whole.target), (part.goal.position, whole.goal.position)):
        assert (a.x, a.y, a.z) == pytest.approx((b.x, b.y, b.z), rel=1e-9, abs=1e-9)
    assert part.pixel == pytest.approx(whole.pixel, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_a_crop_missing_pixels_the_estimate_reads_is_refused(method: GroundingMethod) -> None:
    depth = np.full((48, 64), 2.0, dtype=np.float32)
    query = GoalQuery(
        request_id="c",
        label="thing",
        bbox=BBox(x_min=20, y_min=10, x_max=30, y_max=20),
        intrinsics=CameraIntrinsics(width=64, height=48, fx=50, fy=50, cx=32, cy=24),
        camera_to_map=Transform(
            parent_frame="map",
            child_frame=OPTICAL,
            translation=Point3(x=0.0, y=0.0, z=0.0),
            rotation=Quaternion(x=0.5, y=-0.5, z=0.5, w=-0.5),
        ),
        method=method,
    )
    # The box's own pixels start at column 20; this crop starts at 21.
    short = query.model_copy(update={"depth_offset": (21, 0)})
    with pytest.raises(GroundingError, match="does not hold the pixels") as info:
        estimate_goal(depth[:, 21:], short, GroundingParameters())
    assert info.value.code is ErrorCode.INVALID_DEPTH
    # A crop that would reach past the image of the intrinsics.
    with pytest.raises(GroundingError, match="does not fit the 64x48 image"):
        estimate_goal(
            depth, query.model_copy(update={"depth_offset": (1, 0)}), GroundingParameters()
        )


@settings(max_examples=200, deadline=None)
@given(
    data=st.integers(1, 40).flatmap(
        lambda n: st.lists(
            hnp.arrays(
                np.float64,
                n,
                elements=st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False),
            ),
            min_size=1,
            max_size=3,
        )
    )
)
def test_medians_are_numpys(data: list[np.ndarray]) -> None:
    # Bit for bit: the robust estimate must not move by swapping the median's implementation.
    assert medians(*data) == [float(np.median(column)) for column in data]


def test_medians_of_nothing_are_nan() -> None:
    assert all(math.isnan(m) for m in medians(np.zeros(0), np.zeros(0)))
