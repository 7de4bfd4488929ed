"""World loading: the shipped worlds against the paper, files, and clear schema errors."""

from __future__ import annotations

import math

import pytest

from sim_robot.core.world import (
    WAFFLE_PARTS,
    BoxPart,
    CylinderPart,
    SpherePart,
    WorldError,
    WorldObject,
    available_worlds,
    load_world,
    parse_world,
)

SHIPPED = ["exp1_bus_stop", "exp2_person_mailbox", "exp3_kitchen", "house", "two_chairs"]


def _top(part: BoxPart | CylinderPart | SpherePart) -> float:
    if isinstance(part, BoxPart):
        return part.z + part.size[2]
    if isinstance(part, CylinderPart):
        return part.z + part.height
    return part.z + 2 * part.radius


def _object(world_name: str, label: str) -> WorldObject:
    [obj] = [o for o in load_world(world_name).objects if o.label == label]
    return obj


def test_every_shipped_world_loads() -> None:
    assert available_worlds() == SHIPPED
    for name in SHIPPED:
        world = load_world(name)
        assert world.name == name and world.description
        assert all(o.description for o in world.objects)


def test_experiment2_world_matches_the_paper() -> None:
    world = load_world("exp2_person_mailbox")
    objects = {o.label: o for o in world.objects}
    person, mailbox = objects["person"], objects["mailbox"]
    assert (person.pose.x, person.pose.y) == (5.0, 1.0)
    assert (mailbox.pose.x, mailbox.pose.y) == (5.0, -1.0)
    assert max(_top(p) for p in person.parts) == pytest.approx(1.75)
    assert max(_top(p) for p in mailbox.parts) == pytest.approx(1.1)
    r, g, b = mailbox.colour
    assert b > 2 * max(r, g)  # blue
    assert person.description and mailbox.description
    start = world.robot.start
    assert (start.x, start.y, start.yaw) == (0.0, 0.0, 0.0)
    cam = world.camera
    assert (cam.width, cam.height) == (640, 480)
    assert (cam.mount.x, cam.mount.z) == (0.07, 0.2)
    fx, fy, cx, cy = cam.intrinsics
    assert fx == fy and cx == 319.5 and cy == 239.5
    assert 2 * math.atan(320 / fx) == pytest.approx(1.085595)
    assert cam.noise is None  # Gazebo's ideal depth camera, as in the paper
    assert [c.start.model_dump() for c in world.cases][:3] == [
        {"x": 0.07, "y": -0.05, "yaw": 0.0},
        {"x": -1.93, "y": -2.05, "yaw": 0.0},
        {"x": -0.93, "y": 0.95, "yaw": 0.0},
    ]
    for case in world.cases:
        target = objects[case.target]
        assert case.goal == (target.pose.x, target.pose.y) and case.standoff == 0.3
        assert case.paper.final_pose is not None and case.paper.error is not None
        gap = math.dist(case.paper.final_pose, case.goal)
        assert gap == pytest.approx(case.paper.error, abs=0.01)  # e_nav as the paper defines it
    assert sum(c.paper.error or 0.0 for c in world.cases) / 6 == pytest.approx(0.704, abs=1e-3)


def test_experiment1_shelter_geometry_gives_the_papers_goal() -> None:
    world = load_world("exp1_bus_stop")
    shelter = _object("exp1_bus_stop", "bus stop")
    assert (shelter.pose.x, shelter.pose.y, shelter.pose.yaw) == (18.0, 0.0, 0.0)
    boxes = [p for p in shelter.parts if isinstance(p, BoxPart)]
    # The front posts stand on the line x = 18 (the pose); the back panel's inner face is at 19.28.
    front_posts = [p for p in boxes if p.size[2] == 2.4 and p.x - p.size[0] / 2 == 0.0]
    assert sorted(p.y for p in front_posts) == [-1.55, 1.55]
    panel = max(boxes, key=lambda p: p.size[1] * p.size[2] if p.size[0] < 0.1 else 0.0)
    assert shelter.pose.x + panel.x - panel.size[0] / 2 == pytest.approx(19.28)
    assert world.camera.depth.max >= 20.0 and world.camera.noise is None
    assert [c.name for c in world.cases] == ["exp1-1", "exp1-2", "exp1-3", "exp1-4"]
    assert world.robot.start == world.cases[0].start
    for case in world.cases:
        assert case.target == "bus stop" and case.goal == (18.0, 0.0) and case.standoff == 0.6
        assert case.paper.estimate is not None and case.paper.error is not None
        error = math.dist(case.paper.estimate, case.goal)
        assert error == pytest.approx(case.paper.error, abs=0.01)


def test_experiment3_cases_put_the_targets_where_the_paper_measured_them() -> None:
    world = load_world("exp3_kitchen")
    paper_robot_frame = {
        "exp3-1": ("microwave", (2.25, 0.33), (2.12, 0.34)),
        "exp3-2": ("microwave", (3.92, 0.17), (4.20, 0.00)),
        "exp3-3": ("chair", (0.99, -0.04), (1.58, -0.44)),
        "exp3-4": ("chair", (3.01, -0.19), (3.45, -0.94)),
    }
    assert [c.name for c in world.cases] == list(paper_robot_frame)
    for case in world.cases:
        label, truth, estimate = paper_robot_frame[case.name]
        target = _object("exp3_kitchen", label)
        assert case.target == label and case.goal == (target.pose.x, target.pose.y)
        assert case.start.yaw == 0.0 and case.standoff == 0.5
        assert case.goal[0] - case.start.x == pytest.approx(truth[0], abs=1e-9)
        assert case.goal[1] - case.start.y == pytest.approx(truth[1], abs=1e-9)
        assert case.paper.estimate is not None
        assert case.paper.estimate[0] - case.start.x == pytest.approx(estimate[0], abs=1e-9)
        assert case.paper.estimate[1] - case.start.y == pytest.approx(estimate[1], abs=1e-9)
    # A RealSense D435 colour stream at 640×480: 42° vertical field of view, 0.3–6 m, noisy.
    cam = world.camera
    fx, fy, _, _ = cam.intrinsics
    assert (cam.width, cam.height) == (640, 480)
    assert math.degrees(2 * math.atan(240 / fy)) == pytest.approx(42.6, abs=0.5)
    assert (cam.depth.min, cam.depth.max) == (0.3, 6.0)
    assert cam.noise is not None and cam.noise.sigma_c == 0.005 and cam.noise.baseline == 0.05
    assert world.robot.start == world.cases[0].start
    microwave, table = _object("exp3_kitchen", "microwave"), _object("exp3_kitchen", "table")
    assert min(p.z for p in microwave.parts) == max(_top(p) for p in table.parts)  # on the table


def test_house_has_rooms_repeated_classes_and_clutter() -> None:
    world = load_world("house")
    labels = [o.label for o in world.objects]
    assert labels.count("chair") == 2 and labels.count("box") >= 2
    for label in ("table", "sofa", "plant", "person", "mailbox"):
        assert label in labels
    assert len(world.walls) >= 10 and world.ceiling is not None
    assert world.camera.noise is not None
    assert world.robot.parts == list(WAFFLE_PARTS)  # a TurtleBot3 Waffle body by default


def test_world_from_a_file_path_and_single_shape_shorthand(tmp_path) -> None:
    path = tmp_path / "tiny.yaml"
    path.write_text(
        "name: tiny\n"
        "objects:\n"
        "  - {label: crate, shape: box, size: [1, 2, 0.5], z: 0.1, pose: {x: 3, y: -1}}\n"
        "camera: {width: 64, height: 48, fx: 50}\n"
    )
    world = load_world(str(path))
    (crate,) = world.objects
    (part,) = crate.parts
    assert isinstance(part, BoxPart) and part.size == (1.0, 2.0, 0.5) and part.z == 0.1
    assert world.camera.intrinsics == (50.0, 50.0, 31.5, 23.5)


def test_unknown_world_name_lists_the_shipped_ones() -> None:
    with pytest.raises(WorldError, match="exp2_person_mailbox"):
        load_world("no_such_world")


def test_missing_file_is_a_world_error(tmp_path) -> None:
    with pytest.raises(WorldError, match="cannot read world file"):
        load_world(str(tmp_path / "absent.yaml"))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("name: [unclosed", "not valid YAML"),
        ("- just a list", "top level must be a mapping"),
        ("description: no name", "name: Field required"),
        (
            "name: w\nobjects: [{label: p, shape: cylinder, radius: -1, height: 1}]",
            "objects.0.parts.0.cylinder.radius",
        ),
        ("name: w\nobjects: [{label: p, shape: cone, radius: 1}]", "objects.0.parts.0"),
        (
            "name: w\nobjects: [{label: p, shape: box, size: [1, 1, 1], parts: []}]",
            "either `shape`",
        ),
        ("name: w\nobjects: [{label: p, parts: []}]", "objects.0.parts"),
        ("name: w\nobjects: [{label: '', shape: sphere, radius: 1}]", "objects.0.label"),
        ("name: w\nwalls: [{start: [1, 1], end: [1, 1]}]", "start and end must differ"),
        ("name: w\ncamera: {depth: {min: 5, max: 2}}", "depth min must be below max"),
        ("name: w\ncamera: {hfov: 1.0, fx: 500}", "either hfov or fx"),
        ("name: w\nfloor: {colour: [300, 0, 0]}", "floor.colour"),
        ("name: w\nsky: [1, 2, 3]", "sky: Extra inputs are not permitted"),
        ("name: w\ncamera: {depth_noise: 0.01}", "camera.depth_noise: Extra inputs"),
        ("name: w\ncamera: {noise: {edge_dropout: 1.5}}", "camera.noise.edge_dropout"),
        ("name: w\ncamera: {noise: {sigma_c: -0.1}}", "camera.noise.sigma_c"),
        ("name: w\ncamera: {noise: {seed: -1}}", "camera.noise.seed"),
        (
            "name: w\nfloor: {patches: [{min: [1, 1], max: [0, 2], colour: [1, 2, 3]}]}",
            "patch min must be below max",
        ),
        ("name: w\nceiling: {min: [0, 0], max: [0, 5]}", "ceiling min must be below max"),
        ("name: w\nrobot: {parts: []}", "robot.parts"),
        ("name: w\nrobot: {parts: [{shape: box, size: [1, 1]}]}", "robot.parts.0.box.size"),
        (
            "name: w\ncases: [{name: c, prompt: p, target: ghost, start: {}, goal: [0, 0], "
            "standoff: 0.3}]",
            "target 'ghost' is not an object label",
        ),
        (
            "name: w\nobjects: [{label: a, shape: sphere, radius: 1}]\ncases: ["
            "{name: c, prompt: p, target: a, start: {}, goal: [0, 0], standoff: 0.3},"
            "{name: c, prompt: q, target: a, start: {}, goal: [1, 0], standoff: 0.3}]",
            "case names must be unique",
        ),
    ],
)
def test_schema_errors_name_the_problem(text: str, message: str) -> None:
    with pytest.raises(WorldError) as info:
        parse_world(text, source="test.yaml")
    assert message in str(info.value)
    assert "test.yaml" in str(info.value)
