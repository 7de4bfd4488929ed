"""Renderer and camera frames against hand-computed geometry, the depth noise model, other robots.

Test camera: 640×480, fx = fy = 500, principal point (320, 240) so pixel (320, 240) looks
straight down the optical axis; mounted 0.07 m ahead of base_link at 0.5 m height.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.geometry import transform_matrix
from shared.messages import Pose2D
from sim_robot.core.camera import (
    camera_info_values,
    camera_pose,
    mount_transforms,
    robot_transform,
)
from sim_robot.core.primitives import shade
from sim_robot.core.render import BACKGROUND_ID, FLOOR_ID, STILL_TOLERANCE, Frame, Renderer
from sim_robot.core.world import Mount, Pose, World, available_worlds, load_world, parse_world

CAMERA = "camera: {width: 640, height: 480, fx: 500, cx: 320, cy: 240, mount: {x: 0.07, z: 0.5}}"
FX, CX, CY = 500.0, 320.0, 240.0


def _world(objects: str, extra: str = "", camera: str = CAMERA) -> World:
    return parse_world(f"name: t\n{camera}\nobjects:\n{objects}\n{extra}")


def _noisy_camera(noise: str, depth: str = "{min: 0.2, max: 10.0}") -> str:
    return (
        "camera: {width: 640, height: 480, fx: 500, cx: 320, cy: 240, mount: {x: 0.07, z: 0.5}, "
        f"depth: {depth}, noise: {noise}}}"
    )


def _render(world: World, pose: Pose2D | None = None, **kwargs) -> Frame:
    pose = pose or Pose2D(x=0.0, y=0.0, yaw=0.0)
    return Renderer(world, **kwargs).render(camera_pose(pose, world.camera.mount))


def _start_frame(name: str, case: str | None = None) -> tuple[World, Frame]:
    world = load_world(name)
    start = world.case(case).start if case else world.robot.start
    pose = Pose2D(x=start.x, y=start.y, yaw=start.yaw)
    return world, Renderer(world).render(camera_pose(pose, world.camera.mount))


CUBE = "  - {label: cube, shape: box, size: [1, 1, 1], pose: {x: 5, y: 0}, colour: [200, 30, 30]}"


def test_box_depth_is_along_the_optical_axis() -> None:
    frame = _render(_world(CUBE))
    # Front face at x = 4.5, camera at x = 0.07.
    assert frame.depth[240, 320] == pytest.approx(4.43, abs=1e-5)
    # Off-axis pixel on the same flat face: same z-depth, though the ray is longer.
    assert frame.depth[200, 360] == pytest.approx(4.43, abs=1e-5)
    assert frame.depth.dtype == np.float32


def test_visible_box_bbox_is_its_projection() -> None:
    frame = _render(_world(CUBE))
    (cube,) = frame.visible
    assert cube.label == "cube"
    depth = 4.43
    # Face corners: y = ±0.5 m sideways, z = 0..1 m i.e. 0.5 m above/below the camera.
    u_lo, u_hi = CX - FX * 0.5 / depth, CX + FX * 0.5 / depth
    v_lo, v_hi = CY - FX * 0.5 / depth, CY + FX * 0.5 / depth
    assert (cube.bbox.x_min, cube.bbox.x_max) == (math.ceil(u_lo), math.floor(u_hi) + 1)
    assert (cube.bbox.y_min, cube.bbox.y_max) == (math.ceil(v_lo), math.floor(v_hi) + 1)
    side = math.floor(u_hi) + 1 - math.ceil(u_lo)
    assert cube.pixel_count == side * side
    assert cube.distance_m == pytest.approx(depth, abs=1e-5)
    assert (frame.instances == cube.instance_id).sum() == cube.pixel_count


def test_cylinder_sphere_and_yawed_box_depths() -> None:
    objects = "\n".join(
        [
            "  - {label: drum, shape: cylinder, radius: 0.5, height: 1, pose: {x: 5, y: 0}}",
            "  - {label: ball, shape: sphere, radius: 0.3, z: 0.2, pose: {x: 3, y: 1.5}}",
            "  - {label: crate, shape: box, size: [1, 1, 1], pose: {x: 6, y: -3, yaw: 0.78539816}}",
        ]
    )
    frame = _render(_world(objects))
    assert frame.depth[240, 320] == pytest.approx(4.43, abs=1e-4)
    # Off-axis ray (optical x = a per metre of depth) meets the circle (x − 5)² + y² = 0.25
    # at the smaller root of (1 + a²)t² − 2·4.93·t + 4.93² − 0.25 = 0; t is the z-depth.
    a = (360 - CX) / FX
    qa, qb, qc = 1 + a * a, -2 * 4.93, 4.93**2 - 0.25
    t = (-qb - math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    assert t > 4.43
    assert frame.depth[240, 360] == pytest.approx(t, abs=1e-4)

    # Sphere centre (3, 1.5, 0.5) is at camera height: the pixel aimed at it sees its front point.
    cam = camera_pose(Pose2D(x=0, y=0, yaw=0), Mount(x=0.07, z=0.5))
    centre = np.linalg.inv(cam) @ np.array([3.0, 1.5, 0.5, 1.0])
    u_s = CX + FX * centre[0] / centre[2]
    assert 0 <= u_s < 640
    dist = math.hypot(3 - 0.07, 1.5)
    along = (dist - 0.3) * (centre[2] / dist)  # front point's z-depth on the same ray
    assert frame.depth[240, round(u_s)] == pytest.approx(along, abs=5e-3)

    # Box yawed 45°: its nearest edge (x = 6 − 0.5·√2 on the line y = −3) faces the camera.
    corner = np.linalg.inv(cam) @ np.array([6 - 0.5 * math.sqrt(2), -3.0, 0.5, 1.0])
    u_c = CX + FX * corner[0] / corner[2]
    assert frame.depth[240, round(u_c)] == pytest.approx(corner[2], abs=0.02)


def test_floor_sky_and_depth_range() -> None:
    frame = _render(_world("  []"))
    # Row 340 looks down 100/500 below the axis: meets the floor 0.5 m down at 2.5 m.
    assert frame.depth[340, 320] == pytest.approx(2.5, abs=1e-4)
    assert frame.instances[340, 320] == FLOOR_ID
    # Above the horizon: nothing, depth invalid, background colour.
    assert frame.depth[100, 320] == 0.0
    assert frame.instances[100, 320] == BACKGROUND_ID
    assert tuple(frame.rgb[100, 320]) == (178, 204, 230)
    # Close floor (row 479: 0.5 * 500 / 239 = 1.05 m) is inside range; beyond max reads 0.
    short = parse_world(
        f"name: t\ncamera: {{width: 640, height: 480, fx: 500, cx: 320, cy: 240, "
        f"mount: {{x: 0.07, z: 0.5}}, depth: {{min: 0.2, max: 4.0}}}}\nobjects:\n{CUBE}"
    )
    frame = _render(short)
    assert frame.depth[240, 320] == 0.0  # the cube at 4.43 m is beyond 4 m
    assert frame.instances[240, 320] != BACKGROUND_ID  # but still seen in RGB / segmentation
    assert tuple(frame.rgb[240, 320]) != (178, 204, 230)
    assert frame.depth[479, 320] == pytest.approx(0.5 * 500 / 239, abs=1e-4)


def test_robot_pose_moves_the_view() -> None:
    # Robot at (1, 2) facing +y; the cube 5 m further along +y is dead ahead.
    world = _world("  - {label: cube, shape: box, size: [1, 1, 1], pose: {x: 1, y: 7}}")
    frame = _render(world, Pose2D(x=1.0, y=2.0, yaw=math.pi / 2))
    assert frame.depth[240, 320] == pytest.approx(4.43, abs=1e-5)
    assert [v.label for v in frame.visible] == ["cube"]
    behind = _render(world, Pose2D(x=1.0, y=2.0, yaw=-math.pi / 2))
    assert behind.visible == ()


def test_compound_object_is_one_instance_with_part_colours() -> None:
    world = load_world("exp2_person_mailbox")
    frame = Renderer(world).render(camera_pose(Pose2D(x=0, y=0, yaw=0), world.camera.mount))
    labels = {v.label: v for v in frame.visible}
    assert set(labels) == {"person", "mailbox"}
    person, mailbox = labels["person"], labels["mailbox"]
    # The person stands left of the image centre (+y is left), the mailbox right.
    assert person.bbox.center[0] < 320 < mailbox.bbox.center[0]
    assert person.distance_m == pytest.approx(5 - 0.07 - 0.15, abs=0.2)
    mask = frame.instances == mailbox.instance_id
    colours = {tuple(c) for c in frame.rgb[mask][::50]}
    assert any(b > 2 * max(r, g) for r, g, b in colours)  # blue box
    assert any(abs(int(r) - int(b)) < 20 for r, g, b in colours)  # grey post
    gt = frame.ground_truth(123.0)
    assert (gt.width, gt.height, gt.stamp) == (640, 480, 123.0)
    assert gt.thumbnail.shape == (60, 80)
    assert gt.visible == frame.visible


def test_camera_pose_axes_and_published_chain_agree() -> None:
    yaw = 0.6
    pose = Pose2D(x=2.0, y=-1.0, yaw=yaw)
    mount = Mount(x=0.07, z=0.2)
    t = camera_pose(pose, mount)
    # Optical z looks along the robot's heading, x to its right, y down.
    np.testing.assert_allclose(t[:3, 2], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-12)
    np.testing.assert_allclose(t[:3, 0], [math.sin(yaw), -math.cos(yaw), 0.0], atol=1e-12)
    np.testing.assert_allclose(t[:3, 1], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(
        t[:3, 3], [2.0 + 0.07 * math.cos(yaw), -1.0 + 0.07 * math.sin(yaw), 0.2], atol=1e-12
    )
    chain = transform_matrix(robot_transform(pose, "base_link"))
    for tr in mount_transforms(mount, "base_link"):
        chain = chain @ transform_matrix(tr)
    np.testing.assert_allclose(chain, t, atol=1e-12)
    # Positive pitch tilts the camera down.
    tilted = camera_pose(Pose2D(x=0, y=0, yaw=0), Mount(pitch=0.3))
    assert tilted[2, 2] == pytest.approx(-math.sin(0.3))


def test_camera_info_matches_the_intrinsics() -> None:
    world = load_world("exp2_person_mailbox")
    info = camera_info_values(world.camera, {"sec": 1, "nanosec": 2})
    fx, fy, cx, cy = world.camera.intrinsics
    assert info["k"] == [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    assert info["p"][:3] == [fx, 0.0, cx] and info["p"][5:7] == [fy, cy]
    assert info["header"]["frame_id"] == "camera_color_optical_frame"
    assert (info["width"], info["height"]) == (640, 480)


# ---------------------------------------------------------------- shipped worlds


def test_every_world_renders_every_case_target_from_its_start() -> None:
    for name in available_worlds():
        world = load_world(name)
        renderer = Renderer(world)
        starts: list[tuple[Pose, str | None]] = [(c.start, c.target) for c in world.cases]
        starts = starts or [(world.robot.start, None)]
        for start, target in starts:
            pose = Pose2D(x=start.x, y=start.y, yaw=start.yaw)
            frame = renderer.render(camera_pose(pose, world.camera.mount))
            h, w = world.camera.height, world.camera.width
            assert frame.rgb.shape == (h, w, 3) and frame.rgb.dtype == np.uint8
            assert frame.depth.shape == frame.true_depth.shape == frame.instances.shape == (h, w)
            assert (frame.depth > 0).mean() > 0.3, name  # mostly valid depth
            lo, hi = world.camera.depth.min, world.camera.depth.max
            valid = frame.depth[frame.depth > 0]
            assert valid.min() >= lo and valid.max() <= hi
            if target is not None:
                assert target in {v.label for v in frame.visible}, (name, start)


def test_exp1_centre_pixel_sees_the_shelters_back_panel_through_its_open_front() -> None:
    world, frame = _start_frame("exp1_bus_stop")
    # Camera at x = 0.06 + 0.07; the panel's inner face is the plane x = 19.28.
    assert frame.depth[240, 320] == pytest.approx(19.28 - 0.13, abs=1e-4)
    [shelter] = [v for v in frame.visible if v.label == "bus stop"]
    assert frame.instances[240, 320] == shelter.instance_id
    # The box centre pixel sees the same panel: the paper's method lands at (18.68, ~0).
    u, v = shelter.bbox.center
    fx, fy, cx, cy = world.camera.intrinsics
    z = float(frame.depth[round(v), round(u)]) - 0.6
    t = camera_pose(Pose2D(x=0.06, y=-0.06, yaw=0.0), world.camera.mount)
    goal = t @ np.array([(u - cx) * z / fx, (v - cy) * z / fy, z, 1.0])
    assert goal[0] == pytest.approx(18.68, abs=0.01) and abs(goal[1]) < 0.1


def test_exp2_mailbox_front_face_depth() -> None:
    world, frame = _start_frame("exp2_person_mailbox")
    fx, fy, cx, cy = world.camera.intrinsics
    # The mailbox box (0.45 m, yaw π) at (5, −1): front face x = 4.775, camera at x = 0.07,
    # z = 0.2; its centre (4.775, −1.0, 0.9) is 1.0 m right and 0.7 m up in the optical frame.
    z = 4.775 - 0.07
    u, v = cx + fx * 1.0 / z, cy - fy * 0.7 / z
    assert frame.depth[round(v), round(u)] == pytest.approx(z, abs=1e-4)
    [mailbox] = [o for o in frame.visible if o.label == "mailbox"]
    assert frame.instances[round(v), round(u)] == mailbox.instance_id


def test_exp3_microwave_door_depth_exact_and_with_realsense_noise() -> None:
    world, frame = _start_frame("exp3_kitchen", "exp3-1")
    fx, fy, cx, cy = world.camera.intrinsics
    # Door glass front at x = 5.2 − 0.19 = 5.01; camera at 2.95 + 0.3 = 3.25, z = 0.45. Door
    # centre: y = 0.6 − 0.05 = 0.55, z = 0.79 + 0.1 = 0.89 (yaw π flips the part's y offset).
    z = 5.01 - 3.25
    u, v = cx - fx * (0.55 - 0.27) / z, cy - fy * (0.89 - 0.45) / z
    row, col = round(v), round(u)
    assert frame.true_depth[row, col] == pytest.approx(z, abs=1e-4)
    [microwave] = [o for o in frame.visible if o.label == "microwave"]
    assert frame.instances[row, col] == microwave.instance_id
    patch = frame.depth[row - 3 : row + 4, col - 3 : col + 4]
    sigma = 0.005 * z * z
    assert (patch > 0).sum() >= 40
    assert float(np.median(patch[patch > 0])) == pytest.approx(z, abs=2 * sigma)


def test_house_table_edge_depth() -> None:
    world, frame = _start_frame("house")
    # Robot at (1.0, 2.6) facing +x; the table top's front face (x = 4.3, z 0.71…0.75)
    # crosses the image centre column at row 239.5 − 615 · (0.73 − 0.2) / 3.23 ≈ 139.
    assert frame.true_depth[139, 320] == pytest.approx(4.3 - 1.07, abs=1e-4)
    [table] = [o for o in frame.visible if o.label == "table"]
    assert frame.instances[139, 320] == table.instance_id
    chairs = [o for o in frame.visible if o.label == "chair"]
    assert len(chairs) == 2 and chairs[0].instance_id != chairs[1].instance_id


# ---------------------------------------------------------------- shading, floor, ceiling


def test_faces_and_facets_are_shaded_apart() -> None:
    objects = "\n".join(
        [
            "  - {label: crate, shape: box, size: [1, 1, 1], pose: {x: 4, y: 0, yaw: 0.6}}",
            "  - {label: drum, shape: cylinder, radius: 0.4, height: 1, pose: {x: 4, y: 2}}",
        ]
    )
    frame = _render(_world(objects))
    crate, drum = (
        {tuple(c) for c in frame.rgb[frame.instances == v.instance_id]} for v in frame.visible
    )
    assert len(crate) >= 2  # two visible side faces (and the top) differ
    assert len(drum) >= 3  # the cylinder's side facets


def test_floor_patch_and_ceiling() -> None:
    world = _world(
        "  []",
        "floor: {patches: [{min: [2, -1], max: [3, 1], colour: [255, 0, 0]}]}\n"
        "ceiling: {height: 2.5, min: [-10, -10], max: [10, 10], colour: [200, 200, 200]}",
    )
    frame = _render(world)
    # Row 340 meets the floor at 2.5 m ahead: x = 2.57, inside the patch.
    assert tuple(frame.rgb[340, 320]) == shade((255, 0, 0), np.array([0.0, 0.0, 1.0]))
    assert frame.instances[340, 320] == FLOOR_ID
    # Row 300 meets it at 0.5 · 500 / 60 = 4.17 m: outside the patch, a floor tile colour.
    assert tuple(frame.rgb[300, 320]) != tuple(frame.rgb[340, 320])
    # Row 40 rises 0.4 per metre: meets the ceiling 2 m above the camera 5 m ahead.
    assert frame.depth[40, 320] == pytest.approx(5.0, abs=1e-4)
    assert frame.instances[40, 320] == FLOOR_ID + 1  # the ceiling's id, after the (no) walls
    assert tuple(frame.rgb[40, 320]) == shade((200, 200, 200), np.array([0.0, 0.0, -1.0]))


# ---------------------------------------------------------------- depth noise model

WALL = "  - {label: wall, shape: box, size: [0.2, 20, 5], pose: {x: %s, y: 0}}"


@pytest.mark.parametrize("distance", [2.0, 4.0])
def test_depth_noise_sigma_is_c_z_squared(distance: float) -> None:
    # The wall's face is the plane x = 0.07 + distance: every pixel has exact depth `distance`.
    world = _world(
        WALL % (0.07 + distance + 0.1),
        camera=_noisy_camera(
            "{sigma_c: 0.005, baseline: 0.05, edge_dropout: 0.5, dropout: 0.002, seed: 3}"
        ),
    )
    frame = _render(world)
    # Rows 60…300: the wall (the floor is nearer below row 240 + 500 · 0.5 / 4 = 302.5).
    assert np.all(frame.true_depth[60:300, 100:540] == pytest.approx(distance, abs=1e-4))
    region = frame.depth[60:300, 100:540]
    valid = region[region > 0]
    error = valid - distance
    sigma = 0.005 * distance**2
    assert valid.size > 0.99 * region.size  # only the 0.2 % random dropout
    assert float(error.std()) == pytest.approx(sigma, rel=0.05)
    assert abs(float(error.mean())) < 4 * sigma / math.sqrt(valid.size)


def _edge_scene(noise: str) -> Frame:
    # A 0.61 m cube 1.5 m ahead (front face x = 1.57) in front of a wall 4 m ahead; the cube's
    # left edge is at u = 320 − 500 · 0.305 / 1.5 = 218.3, its right edge at u = 421.7.
    cube = "  - {label: cube, shape: box, size: [0.61, 0.61, 0.61], z: 0.195, pose: {x: 1.875}}"
    return _render(_world(WALL % 4.17 + "\n" + cube, camera=_noisy_camera(noise)))


def test_stereo_shadow_left_of_a_near_object_and_holes_at_its_edges() -> None:
    frame = _edge_scene("{sigma_c: 0, baseline: 0.05, edge_dropout: 1.0, dropout: 0}")
    row = frame.depth[240]
    assert np.all(row[225:415] == pytest.approx(1.5, abs=1e-5))  # cube face, exact (σ = 0)
    # Seen from the second imager 5 cm to the right, the cube hides the wall left of it over
    # f · B · (1/1.5 − 1/4) = 10.4 px (minus the 0.5 px margin): columns 210…218.
    assert np.all(row[210:219] == 0.0)
    assert np.all(row[190:209] == pytest.approx(4.0, abs=1e-5))
    # No shadow on the right; the pixels whose 3×3 neighbourhood spans the jump are holes.
    assert row[421] == 0.0 and row[422] == 0.0
    assert np.all(row[423:600] == pytest.approx(4.0, abs=1e-5))
    # The top edge (v = 240 − 500 · 0.305 / 1.5 = 138.3): rows 138 and 139 are holes.
    assert np.all(frame.depth[138:140, 300:340] == 0.0)
    assert np.all(frame.depth[140:145, 300:340] > 0.0)


def test_edge_holes_follow_their_probability_and_dropout_its_rate() -> None:
    frame = _edge_scene("{sigma_c: 0, baseline: 0, edge_dropout: 0.5, dropout: 0, seed: 7}")
    right_edge = frame.depth[150:330, 421:423]  # columns 421, 422: edge pixels, no shadow
    assert (right_edge == 0).mean() == pytest.approx(0.5, abs=0.1)
    assert np.all(frame.depth[150:330, 200:210] > 0)  # no baseline: no shadow band
    frame = _edge_scene("{sigma_c: 0, baseline: 0, edge_dropout: 0, dropout: 0.01, seed: 7}")
    inside = frame.depth[150:330, 230:410]
    assert (inside == 0).mean() == pytest.approx(0.01, rel=0.2)


def test_beyond_range_reads_zero_with_noise_too() -> None:
    noise = "{sigma_c: 0.005, baseline: 0.05, edge_dropout: 0.5, dropout: 0.002}"
    far = _render(_world(WALL % 6.17, camera=_noisy_camera(noise, "{min: 0.3, max: 5.0}")))
    assert np.all(far.depth[100:200] == 0.0)  # the wall at 6 m is beyond 5 m
    assert np.all(far.true_depth[100:200] == pytest.approx(6.0, abs=1e-4))
    assert far.depth[479, 320] > 0.0  # the floor 1.05 m ahead is in range
    near = _render(_world(WALL % 0.37, camera=_noisy_camera(noise, "{min: 0.4, max: 5.0}")))
    assert np.all(near.depth == 0.0)  # everything is closer than 0.4 m
    valid = far.depth[far.depth > 0]
    assert valid.min() >= 0.3 and valid.max() <= 5.0


def test_noise_leaves_colour_segmentation_and_boxes_untouched() -> None:
    noise = "{sigma_c: 0.01, baseline: 0.05, edge_dropout: 0.5, dropout: 0.01}"
    scene = WALL % 4.17 + "\n" + CUBE.replace("x: 5", "x: 2.5")
    ideal = _render(_world(scene))
    noisy = _render(_world(scene, camera=_noisy_camera(noise)))
    assert noisy.visible == ideal.visible and noisy.visible
    np.testing.assert_array_equal(noisy.instances, ideal.instances)
    np.testing.assert_array_equal(noisy.rgb, ideal.rgb)
    np.testing.assert_array_equal(noisy.true_depth, ideal.true_depth)
    assert not np.array_equal(noisy.depth, ideal.depth)


def test_noise_is_deterministic_for_a_seed() -> None:
    world = _world(WALL % 3.17, camera=_noisy_camera("{seed: 5}"))
    pose = camera_pose(Pose2D(x=0.0, y=0.0, yaw=0.0), world.camera.mount)
    a, b = Renderer(world), Renderer(world)
    first = [a.render(pose).depth for _ in range(2)]
    second = [b.render(pose).depth for _ in range(2)]
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    assert not np.array_equal(first[0], first[1])  # a new draw every frame
    other = Renderer(world, seed=6).render(pose).depth  # the argument overrides the world's
    assert not np.array_equal(other, first[0])


# ---------------------------------------------------------------- other robots

BODY = "robot: {label: robot, colour: [200, 20, 20], parts: [{shape: box, size: [0.4, 0.4, 0.4]}]}"


def test_other_robots_are_drawn_and_segmented() -> None:
    world = _world(CUBE, BODY)
    renderer = Renderer(world)
    pose = camera_pose(Pose2D(x=0.0, y=0.0, yaw=0.0), world.camera.mount)
    alone = renderer.render(pose)
    assert [v.label for v in alone.visible] == ["cube"]
    frame = renderer.render(
        pose, others=[Pose2D(x=3.0, y=0.0, yaw=0.0), Pose2D(x=2.5, y=-1.5, yaw=0.4)]
    )
    robots = {v.instance_id: v for v in frame.visible if v.label == "robot"}
    assert set(robots) == {renderer.first_robot_id, renderer.first_robot_id + 1}
    # The first robot's back face is x = 2.8, 2.73 m from the camera; its body (z 0…0.4) is
    # 0.3 m below the camera at row 240 + 500 · 0.3 / 2.73 = 294.9.
    assert frame.depth[295, 320] == pytest.approx(2.73, abs=1e-4)
    assert frame.instances[295, 320] == renderer.first_robot_id
    assert tuple(frame.rgb[295, 320]) == shade((200, 20, 20), np.array([-1.0, 0.0, 0.0]))
    # It hides the lower middle of the cube behind it.
    [cube_alone] = [v for v in alone.visible if v.label == "cube"]
    [cube] = [v for v in frame.visible if v.label == "cube"]
    assert cube.pixel_count < cube_alone.pixel_count
    assert renderer.labels == {renderer.first_robot_id - 1: "cube"}  # per frame only


def test_a_still_view_reuses_its_geometry_and_any_change_renders_anew() -> None:
    world = _world(CUBE, BODY, camera=_noisy_camera("{sigma_c: 0.01, dropout: 0.01}"))
    renderer = Renderer(world)
    pose = camera_pose(Pose2D(x=0.0, y=0.0, yaw=0.0), world.camera.mount)
    robot = [Pose2D(x=3.0, y=0.0, yaw=0.0)]
    first, again = renderer.render(pose, robot), renderer.render(pose, robot)
    assert again.rgb is first.rgb and again.instances is first.instances
    assert not again.rgb.flags.writeable and not again.true_depth.flags.writeable
    assert not np.array_equal(again.depth, first.depth)  # the noise is drawn anew
    # Each change re-renders: the result is what a fresh renderer draws for that view.
    moved_robot = [Pose2D(x=3.0, y=0.5, yaw=0.0)]
    turned = camera_pose(Pose2D(x=0.0, y=0.0, yaw=0.05), world.camera.mount)
    for view, others in ((pose, moved_robot), (turned, moved_robot), (turned, []), (pose, robot)):
        frame = renderer.render(view, others)
        fresh = Renderer(world).render(view, others)
        np.testing.assert_array_equal(frame.rgb, fresh.rgb)
        np.testing.assert_array_equal(frame.true_depth, fresh.true_depth)
        assert frame.visible == fresh.visible
    assert not np.array_equal(renderer.render(pose, moved_robot).rgb, first.rgb)


def test_a_view_that_moved_less_than_the_tolerance_is_the_same_view() -> None:
    world = _world(CUBE, BODY)
    renderer = Renderer(world)
    base = Pose2D(x=0.0, y=0.0, yaw=0.0)
    robot = [Pose2D(x=3.0, y=0.0, yaw=0.0)]
    first = renderer.render(camera_pose(base, world.camera.mount), robot)
    creep = STILL_TOLERANCE / 2
    crept = camera_pose(Pose2D(x=creep, y=-creep, yaw=creep), world.camera.mount)
    again = renderer.render(crept, [Pose2D(x=3.0 + creep, y=creep, yaw=-creep)])
    assert again.rgb is first.rgb
    # Past the tolerance it is a new view, drawn as a fresh renderer draws it.
    past = STILL_TOLERANCE * 2
    for view, others in (
        (camera_pose(Pose2D(x=past, y=0.0, yaw=0.0), world.camera.mount), robot),
        (camera_pose(base, world.camera.mount), [Pose2D(x=3.0, y=0.0, yaw=past)]),
        (camera_pose(base, world.camera.mount), robot + robot),
    ):
        frame = renderer.render(view, others)
        assert frame.rgb is not first.rgb
        np.testing.assert_array_equal(frame.rgb, Renderer(world).render(view, others).rgb)


def test_a_waffle_is_seen_in_a_shipped_world() -> None:
    world = load_world("exp2_person_mailbox")
    renderer = Renderer(world)
    pose = camera_pose(Pose2D(x=0.0, y=0.0, yaw=0.0), world.camera.mount)
    frame = renderer.render(pose, others=[Pose2D(x=2.0, y=0.3, yaw=2.0)])
    [robot] = [v for v in frame.visible if v.label == "robot"]
    # The Waffle is 0.141 m tall (camera 0.2 m high, 2 m away): a small box at the horizon.
    assert robot.distance_m == pytest.approx(2.0 - 0.07, abs=0.25)
    assert robot.bbox.y_max > 240 > robot.bbox.y_min


def test_a_hidden_object_leaves_the_view_and_comes_back() -> None:
    world = load_world("exp2_person_mailbox")
    renderer = Renderer(world)
    camera = camera_pose(Pose2D(x=0, y=0, yaw=0), world.camera.mount)
    assert {v.label for v in renderer.render(camera).visible} == {"person", "mailbox"}
    assert renderer.hide("mailbox") == ["mailbox"]
    assert {v.label for v in renderer.render(camera).visible} == {"person"}  # the still view too
    assert renderer.hide("mailbox", hidden=False) == []
    assert {v.label for v in renderer.render(camera).visible} == {"person", "mailbox"}
