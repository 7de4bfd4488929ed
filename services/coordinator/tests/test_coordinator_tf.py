"""TF buffer: quaternion math, slerp, chain lookups and interpolation, with hand-computed values;
and the camera pose a capture takes at the image stamp, or why it cannot (``tf_unavailable``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coordinator.core.frames import (
    COLOR_ENCODINGS,
    DEPTH_ENCODINGS,
    CaptureError,
    FrameStore,
    capture,
    read_image,
)
from coordinator.core.tf import (
    RigidTransform,
    TfBuffer,
    TfError,
    interpolate,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    slerp,
)
from shared.messages import CameraIntrinsics, ErrorCode, Point3, Quaternion, Transform
from shared.ros.codec import RosCodec
from shared.ros.convert import seconds_to_stamp
from shared.ros.images import depth_image, rgb_image

S45 = math.sqrt(0.5)
YAW90 = (0.0, 0.0, S45, S45)
# camera_link <- camera_color_optical_frame: optical z forward, x right, y down.
OPTICAL = (-0.5, 0.5, -0.5, 0.5)


def yaw_q(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def msg(parent: str, child: str, xyz=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0)) -> Transform:
    return Transform(
        parent_frame=parent,
        child_frame=child,
        translation=Point3(x=xyz[0], y=xyz[1], z=xyz[2]),
        rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
    )


def approx(values, expected, tol: float = 1e-9) -> bool:
    return all(abs(a - b) <= tol for a, b in zip(values, expected, strict=True))


def same_rotation(q1, q2, tol: float = 1e-9) -> bool:
    return approx(q1, q2, tol) or approx(q1, tuple(-c for c in q2), tol)


def yaw_of(q) -> float:
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


# ---------------------------------------------------------------- quaternions


def test_two_quarter_turns_make_a_half_turn() -> None:
    assert approx(quat_multiply(YAW90, YAW90), (0.0, 0.0, 1.0, 0.0))


def test_rotate_vector() -> None:
    assert approx(quat_rotate(YAW90, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0))
    # The optical frame's z (forward) is camera_link's x; its x (right) is -y; its y (down) is -z.
    assert approx(quat_rotate(OPTICAL, (0.0, 0.0, 1.0)), (1.0, 0.0, 0.0))
    assert approx(quat_rotate(OPTICAL, (1.0, 0.0, 0.0)), (0.0, -1.0, 0.0))
    assert approx(quat_rotate(OPTICAL, (0.0, 1.0, 0.0)), (0.0, 0.0, -1.0))


def test_normalize_scales_and_rejects_degenerate() -> None:
    assert approx(quat_normalize((0.0, 0.0, 0.0, 2.0)), (0.0, 0.0, 0.0, 1.0))
    with pytest.raises(ValueError):
        quat_normalize((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        quat_normalize((math.nan, 0.0, 0.0, 1.0))


def test_slerp_endpoints_and_midpoint() -> None:
    identity = (0.0, 0.0, 0.0, 1.0)
    assert approx(slerp(identity, YAW90, 0.0), identity)
    assert approx(slerp(identity, YAW90, 1.0), YAW90)
    mid = slerp(identity, YAW90, 0.5)
    assert approx(mid, (0.0, 0.0, math.sin(math.pi / 8), math.cos(math.pi / 8)))
    assert yaw_of(slerp(identity, YAW90, 0.25)) == pytest.approx(math.pi / 8)


def test_slerp_takes_the_short_way() -> None:
    # -q is the same rotation as q: the midpoint is still a 45 degree turn, not 135.
    x, y, z, w = YAW90
    negated = (-x, -y, -z, -w)
    assert yaw_of(slerp((0.0, 0.0, 0.0, 1.0), negated, 0.5)) == pytest.approx(math.pi / 4)
    # From +170 deg to -170 deg the short way passes through 180 deg.
    assert abs(yaw_of(slerp(yaw_q(math.radians(170)), yaw_q(math.radians(-170)), 0.5))) == (
        pytest.approx(math.pi)
    )


def test_slerp_of_nearly_equal_rotations_stays_unit() -> None:
    q = slerp(yaw_q(0.3), yaw_q(0.3 + 1e-6), 0.5)
    assert math.sqrt(sum(c * c for c in q)) == pytest.approx(1.0)
    assert yaw_of(q) == pytest.approx(0.3 + 0.5e-6)


# ---------------------------------------------------------------- rigid transforms


def test_compose_inverse_apply() -> None:
    map_odom = RigidTransform((1.0, 0.0, 0.0), YAW90)
    odom_base = RigidTransform((2.0, 0.0, 0.0))
    map_base = map_odom.compose(odom_base)
    assert approx(map_base.translation, (1.0, 2.0, 0.0))
    assert same_rotation(map_base.rotation, YAW90)
    assert approx(map_base.apply((1.0, 0.0, 0.0)), (1.0, 3.0, 0.0))
    back = map_base.inverse()
    assert approx(back.apply((1.0, 3.0, 0.0)), (1.0, 0.0, 0.0))
    identity = map_base.compose(back)
    assert approx(identity.translation, (0.0, 0.0, 0.0))
    assert same_rotation(identity.rotation, (0.0, 0.0, 0.0, 1.0))


def test_interpolate_is_linear_in_translation_and_slerp_in_rotation() -> None:
    a = RigidTransform((0.0, 0.0, 0.0))
    b = RigidTransform((2.0, -4.0, 1.0), YAW90)
    mid = interpolate(a, b, 0.25)
    assert approx(mid.translation, (0.5, -1.0, 0.25))
    assert yaw_of(mid.rotation) == pytest.approx(math.pi / 8)


def test_from_message_normalizes_and_validates() -> None:
    rigid = RigidTransform.from_message(msg("a", "b", (1, 2, 3), (0, 0, 0, 3)))
    assert rigid.rotation == (0.0, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError):
        RigidTransform.from_message(msg("a", "b", (math.inf, 0, 0)))
    with pytest.raises(ValueError):
        RigidTransform.from_message(msg("a", "b", q=(0, 0, 0, 0)))


# ---------------------------------------------------------------- buffer


def robot_tree(buffer: TfBuffer) -> None:
    """map -> odom -> base_link (dynamic, t=10 and 11) -> camera_link -> optical (static)."""
    buffer.add(10.0, msg("map", "odom", (1.0, 0.0, 0.0)), static=False)
    buffer.add(11.0, msg("map", "odom", (1.0, 0.0, 0.0)), static=False)
    buffer.add(10.0, msg("odom", "base_link", (2.0, 1.0, 0.0), YAW90), static=False)
    buffer.add(11.0, msg("odom", "base_link", (4.0, 1.0, 0.0), yaw_q(math.pi)), static=False)
    buffer.add(0.0, msg("base_link", "camera_link", (0.1, 0.0, 0.3)), static=True)
    buffer.add(0.0, msg("camera_link", "camera_color_optical_frame", q=OPTICAL), static=True)


def test_chain_from_optical_frame_to_map() -> None:
    buffer = TfBuffer(tolerance_s=0.2)
    robot_tree(buffer)
    t = buffer.lookup("map", "camera_color_optical_frame", 10.0)
    # Robot at (3, 1) in map facing +y; the camera 0.1 m ahead and 0.3 m up.
    assert approx(t.translation, (3.0, 1.1, 0.3))
    # 2 m straight ahead of the camera, and 0.5 m to its right (the robot's right is +x).
    assert approx(t.apply((0.0, 0.0, 2.0)), (3.0, 3.1, 0.3))
    assert approx(t.apply((0.5, 0.0, 2.0)), (3.5, 3.1, 0.3))
    # 1 m below the optical axis (image y is down) is 1 m lower in the map.
    assert approx(t.apply((0.0, 1.0, 2.0)), (3.0, 3.1, -0.7))
    reverse = buffer.lookup("camera_color_optical_frame", "map", 10.0)
    assert approx(reverse.apply((3.0, 3.1, 0.3)), (0.0, 0.0, 2.0))


def test_lookup_between_branches_through_common_ancestor() -> None:
    buffer = TfBuffer()
    robot_tree(buffer)
    buffer.add(0.0, msg("base_link", "lidar", (-0.2, 0.0, 0.5)), static=True)
    t = buffer.lookup("lidar", "camera_link", 10.0)
    assert approx(t.translation, (0.3, 0.0, -0.2))
    assert buffer.lookup("odom", "odom", 10.0) == RigidTransform()


def test_lookup_interpolates_between_samples() -> None:
    buffer = TfBuffer()
    robot_tree(buffer)
    t = buffer.lookup("odom", "base_link", 10.25)
    assert approx(t.translation, (2.5, 1.0, 0.0))
    assert yaw_of(t.rotation) == pytest.approx(math.pi / 2 + math.pi / 8)
    chained = buffer.lookup("map", "camera_link", 10.5)
    # base at (4, 1) in map (3, 1) + half of (2, 0) step; yaw 135 deg; camera 0.1 m ahead.
    assert approx(chained.translation, (4.0 - 0.1 * S45, 1.0 + 0.1 * S45, 0.3))


def test_lookup_holds_within_tolerance_and_fails_beyond() -> None:
    buffer = TfBuffer(tolerance_s=0.2)
    robot_tree(buffer)
    assert approx(buffer.lookup("odom", "base_link", 11.15).translation, (4.0, 1.0, 0.0))
    assert approx(buffer.lookup("odom", "base_link", 9.9).translation, (2.0, 1.0, 0.0))
    with pytest.raises(TfError) as newer:
        buffer.lookup("map", "camera_color_optical_frame", 11.5)
    # The chain is walked from the camera up: odom <- base_link is the first edge too old.
    assert str(newer.value) == (
        "no odom <- base_link transform at 11.500: its newest sample is 0.500 s older, beyond "
        "the 0.2 s tolerance (is /tf still published, on the same clock as the images?)"
    )
    with pytest.raises(TfError) as older:
        buffer.lookup("map", "base_link", 9.5)
    assert "at 9.500: the time is before the first sample received, the oldest sample is " in (
        str(older.value)
    )
    assert "0.500 s later" in str(older.value)


def test_newest_data_when_no_time_is_given() -> None:
    buffer = TfBuffer()
    robot_tree(buffer)
    t = buffer.lookup("map", "base_link")
    assert approx(t.translation, (5.0, 1.0, 0.0))
    assert same_rotation(t.rotation, yaw_q(math.pi))


def test_static_edges_hold_at_any_time() -> None:
    buffer = TfBuffer(tolerance_s=0.0)
    robot_tree(buffer)
    assert approx(buffer.lookup("base_link", "camera_link", 1e9).translation, (0.1, 0.0, 0.3))


def test_unknown_and_disconnected_frames() -> None:
    buffer = TfBuffer()
    robot_tree(buffer)
    with pytest.raises(TfError, match="unknown frame 'gripper'"):
        buffer.lookup("map", "gripper", 10.0)
    buffer.add(10.0, msg("world", "other_robot"), static=True)
    with pytest.raises(TfError, match="not connected"):
        buffer.lookup("map", "other_robot", 10.0)
    with pytest.raises(TfError, match="none yet"):
        TfBuffer().lookup("map", "base_link")


def test_history_is_bounded() -> None:
    buffer = TfBuffer(history_s=1.0, tolerance_s=0.2)
    for i in range(4):
        buffer.add(i * 0.5, msg("odom", "base_link", (float(i), 0.0, 0.0)), static=False)
    with pytest.raises(TfError) as info:
        buffer.lookup("odom", "base_link", 0.2)  # t=0 was dropped: only 0.5 .. 1.5 remain
    assert str(info.value) == (
        "no odom <- base_link transform at 0.200: the time is older than the 1 s of history "
        "kept, the oldest sample is 0.300 s later"
    )
    assert approx(buffer.lookup("odom", "base_link", 0.75).translation, (1.5, 0.0, 0.0))


def test_out_of_order_and_repeated_samples() -> None:
    buffer = TfBuffer()
    buffer.add(2.0, msg("odom", "base_link", (2.0, 0.0, 0.0)), static=False)
    buffer.add(1.0, msg("odom", "base_link", (0.0, 0.0, 0.0)), static=False)
    assert approx(buffer.lookup("odom", "base_link", 1.5).translation, (1.0, 0.0, 0.0))
    buffer.add(2.0, msg("odom", "base_link", (4.0, 0.0, 0.0)), static=False)
    assert approx(buffer.lookup("odom", "base_link", 1.5).translation, (2.0, 0.0, 0.0))


def test_reparenting_starts_a_fresh_history() -> None:
    buffer = TfBuffer()
    buffer.add(1.0, msg("odom", "base_link", (1.0, 0.0, 0.0)), static=False)
    buffer.add(2.0, msg("map", "base_link", (5.0, 0.0, 0.0)), static=False)
    assert approx(buffer.lookup("map", "base_link").translation, (5.0, 0.0, 0.0))
    with pytest.raises(TfError, match="unknown frame 'odom'"):
        buffer.lookup("odom", "base_link")


def test_loops_are_reported() -> None:
    buffer = TfBuffer()
    buffer.add(0.0, msg("a", "b"), static=True)
    buffer.add(0.0, msg("b", "a"), static=True)
    with pytest.raises(TfError, match="loop"):
        buffer.lookup("a", "b")


def test_degenerate_transforms_are_refused() -> None:
    buffer = TfBuffer()
    with pytest.raises(ValueError):
        buffer.add(0.0, msg("a", "a"), static=True)
    with pytest.raises(ValueError):
        buffer.add(0.0, msg("a", "b", q=(0, 0, 0, 0)), static=True)
    with pytest.raises(TfError, match="none yet"):
        buffer.lookup("a", "b")


def test_lookup_message_names_the_frames() -> None:
    buffer = TfBuffer()
    robot_tree(buffer)
    t = buffer.lookup_message("map", "camera_color_optical_frame", 10.0)
    assert (t.parent_frame, t.child_frame) == ("map", "camera_color_optical_frame")
    assert approx((t.translation.x, t.translation.y, t.translation.z), (3.0, 1.1, 0.3))


def test_a_time_that_is_not_a_time_is_refused() -> None:
    buffer = TfBuffer()
    robot_tree(buffer)
    with pytest.raises(TfError, match="not a time"):
        buffer.lookup("map", "base_link", math.nan)


# ---------------------------------------------------------------- at the image stamp, in capture

CODEC = RosCodec()


def frames_at(stamp: float) -> FrameStore:
    """A store holding one fresh 4x3 RGB-D pair stamped ``stamp``, with its camera_info."""
    store = FrameStore(clock=lambda: 100.0)
    frame = "camera_color_optical_frame"
    rgb = rgb_image(CODEC, np.zeros((3, 4, 3), np.uint8), seconds_to_stamp(stamp), frame)
    store.add_color(read_image(CODEC, CODEC.encode(rgb), 100.0, COLOR_ENCODINGS))
    depth = depth_image(CODEC, np.ones((3, 4)), seconds_to_stamp(stamp), frame, "16UC1")
    store.add_depth(read_image(CODEC, CODEC.encode(depth), 100.0, DEPTH_ENCODINGS))
    store.set_intrinsics(CameraIntrinsics(width=4, height=3, fx=2.0, fy=2.0, cx=2.0, cy=1.5))
    return store


def capture_at(stamp: float, buffer: TfBuffer) -> Transform:
    return capture(
        frames_at(stamp), buffer, map_frame="map", max_age_s=2.0, wait_s=0.0
    ).camera_to_map


def capture_failure(stamp: float, buffer: TfBuffer) -> str:
    with pytest.raises(CaptureError) as info:
        capture_at(stamp, buffer)
    assert info.value.error.code is ErrorCode.TF_UNAVAILABLE
    return info.value.error.message


def test_capture_takes_the_camera_pose_at_the_image_stamp_interpolated() -> None:
    buffer = TfBuffer(tolerance_s=0.2)
    robot_tree(buffer)
    # At 10.5 the base is halfway from (3, 1) to (5, 1) in map, turning from 90° to 180°:
    # yaw 135°, so the camera 0.1 m ahead is at (4 - 0.1·√½, 1 + 0.1·√½, 0.3).
    t = capture_at(10.5, buffer)
    assert approx(
        (t.translation.x, t.translation.y, t.translation.z), (4 - 0.1 * S45, 1 + 0.1 * S45, 0.3)
    )
    # Not "now" (the newest sample, yaw 180°, x = 5): the image's own time.
    assert not approx((t.translation.x,), (4.9,), tol=0.05)


def test_capture_when_the_transform_is_too_old_for_the_image() -> None:
    buffer = TfBuffer(tolerance_s=0.2)
    robot_tree(buffer)
    assert approx((capture_at(11.2, buffer).translation.x,), (4.9,))  # held within tolerance
    message = capture_failure(11.25, buffer)
    assert message == (
        "Cannot place the camera in 'map' at the image time: no odom <- base_link transform "
        "at 11.250: its newest sample is 0.250 s older, beyond the 0.2 s tolerance (is /tf "
        "still published, on the same clock as the images?)"
    )


def test_capture_when_the_image_is_older_than_the_tf_history() -> None:
    buffer = TfBuffer(history_s=1.0, tolerance_s=0.2)
    for i in range(5):  # 0.0 .. 2.0 received; history keeps 1.0 .. 2.0
        buffer.add(i * 0.5, msg("map", "base_link", (float(i), 0.0, 0.0)), static=False)
    buffer.add(0.0, msg("base_link", "camera_color_optical_frame", q=OPTICAL), static=True)
    assert approx((capture_at(0.85, buffer).translation.x,), (2.0,))  # held within tolerance
    assert "the time is older than the 1 s of history kept, the oldest sample is 0.500 s later" in (
        capture_failure(0.5, buffer)
    )
    fresh = TfBuffer(tolerance_s=0.2)
    fresh.add(5.0, msg("map", "base_link"), static=False)
    fresh.add(0.0, msg("base_link", "camera_color_optical_frame", q=OPTICAL), static=True)
    assert "before the first sample received, the oldest sample is 1.000 s later" in (
        capture_failure(4.0, fresh)
    )


def test_capture_when_the_transform_is_missing() -> None:
    buffer = TfBuffer()
    buffer.add(0.0, msg("base_link", "camera_color_optical_frame", q=OPTICAL), static=True)
    assert "unknown frame 'map'" in capture_failure(1.0, buffer)
    buffer.add(1.0, msg("world", "map"), static=False)
    assert "'map' and 'camera_color_optical_frame' are not connected" in capture_failure(
        1.0, buffer
    )
