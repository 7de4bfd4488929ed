"""Accuracy of the ``paper`` and ``robust`` goal estimators on the simulator's worlds.

Run: ``.venv/bin/python bench/grounding_accuracy.py [--frames N] [--jitter F] [--seed S]``.

Frames are rendered by ``sim_robot``'s Renderer with its RealSense-like depth noise switched on
(``CameraSpec.noise``: σ = 0.005·z², stereo occlusion band, edge holes, dropout — the defaults
of ``DepthNoise`` where a world has no noise model of its own). Both methods get the *same*
noisy frame, the target's ground-truth box (``VisibleObject.bbox``, each edge optionally moved
by up to ``--jitter`` of the box size, like a VLM's box) and the same δ. No map is used: this
measures the estimators, not the free-space snap.

Definitions (all on the floor plane, map x-y):

- R, the robot: the camera origin projected on the floor.
- S, the target's true position: its *visible surface centre* — the mean of the 3-D points of
  the target's pixels (the renderer's instance mask) at their exact depth (``true_depth``).
  That is what a camera can see of the object, and where "δ from the object" starts.
- target error: |estimated target − S| (``GoalEstimate.target``: paper = the box centre
  back-projected at its window depth d, robust = the depth cluster's centre).
- ideal goal: G* = S − δ·(S − R)/|S − R|, the point δ short of S on the line from the robot.
- goal error: |estimated goal − G*|.
- range: |S − R|.

Cases: every world's own evaluation cases (the paper's table rows, the house tour) and a range
sweep — the person and the mailbox of Exp. 2 from 2 to 8.5 m, the bus stop of Exp. 1 from 6 to
21 m — each over ``--frames`` noise draws.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from grounding.core import GroundingError, GroundingParameters, estimate_goal
from shared.geometry import transform_from_matrix
from shared.messages import (
    BBox,
    CameraIntrinsics,
    GoalEstimate,
    GoalQuery,
    GroundingMethod,
    Pose2D,
    Transform,
)
from sim_robot.core.camera import OPTICAL_FRAME, camera_pose
from sim_robot.core.ground_truth import VisibleObject
from sim_robot.core.render import Frame, Renderer
from sim_robot.core.world import DepthNoise, World, load_world

METHODS = (GroundingMethod.PAPER, GroundingMethod.ROBUST)
RANGE_BINS = ((0.0, 3.5), (3.5, 6.5), (6.5, 10.0), (10.0, 16.0), (16.0, 30.0))


@dataclass(frozen=True)
class Case:
    """One target seen from one robot pose."""

    name: str
    world: str
    target: str
    start: tuple[float, float, float]
    standoff: float


@dataclass
class Sample:
    """One frame of one case: the range and, per method, (target error, goal error) or None."""

    case: str
    range_m: float
    errors: dict[GroundingMethod, tuple[float, float] | None]


def cases(params: GroundingParameters) -> list[Case]:
    """Return the worlds' own cases and the range sweep."""
    out: list[Case] = []
    for name in ("exp1_bus_stop", "exp2_person_mailbox", "exp3_kitchen", "house"):
        world = load_world(name)
        for case in world.cases:
            pose = (case.start.x, case.start.y, case.start.yaw)
            out.append(Case(case.name, name, case.target, pose, case.standoff))
    for label, y in (("person", 1.0), ("mailbox", -1.0)):
        for r in (2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.5):
            # Facing the target from r metres short of its pose, along x.
            pose = (5.0 - r, y, 0.0)
            standoff = params.standoff_for(label)
            out.append(Case(f"{label}@{r:g}m", "exp2_person_mailbox", label, pose, standoff))
    for r in (6.0, 10.0, 14.0, 18.0, 21.0):
        pose = (18.0 - r, 0.0, 0.0)
        out.append(Case(f"bus stop@{r:g}m", "exp1_bus_stop", "bus stop", pose, 0.6))
    return out


def with_noise(world: World) -> World:
    """Return the world with a depth noise model (its own, else the RealSense-like default)."""
    if world.camera.noise is not None:
        return world
    camera = world.camera.model_copy(update={"noise": DepthNoise()})
    return world.model_copy(update={"camera": camera})


def transform_of(matrix: np.ndarray) -> Transform:
    """Return T_map←optical (4×4) as a message transform."""
    return transform_from_matrix(matrix, "map", OPTICAL_FRAME)


def surface_centre(
    frame: Frame, target: VisibleObject, world: World, t_map_cam: np.ndarray
) -> np.ndarray:
    """Return the floor (x, y) of the mean of the target's exact 3-D surface points."""
    fx, fy, cx, cy = world.camera.intrinsics
    rows, cols = np.nonzero((frame.instances == target.instance_id) & (frame.true_depth > 0))
    z = frame.true_depth[rows, cols].astype(np.float64)
    points = np.stack([(cols - cx) * z / fx, (rows - cy) * z / fy, z, np.ones_like(z)])
    in_map = t_map_cam @ points
    return np.array([in_map[0].mean(), in_map[1].mean()])


def jittered(box: BBox, amount: float, rng: np.random.Generator) -> BBox:
    """Move each edge by up to ``amount`` of the box's size (keeping it a box)."""
    if amount <= 0:
        return box
    w, h = box.x_max - box.x_min, box.y_max - box.y_min
    dx = rng.uniform(-amount, amount, 2) * w
    dy = rng.uniform(-amount, amount, 2) * h
    x0, x1 = box.x_min + dx[0], box.x_max + dx[1]
    y0, y1 = box.y_min + dy[0], box.y_max + dy[1]
    return BBox(x_min=min(x0, x1 - 1), y_min=min(y0, y1 - 1), x_max=x1, y_max=y1)


def run_case(
    case: Case, frames: int, jitter: float, seed: int, params: GroundingParameters
) -> Iterable[Sample]:
    """Render the case's noisy frames and score both methods on each."""
    world = with_noise(load_world(case.world))
    fx, fy, cx, cy = world.camera.intrinsics
    k = CameraIntrinsics(
        width=world.camera.width, height=world.camera.height, fx=fx, fy=fy, cx=cx, cy=cy
    )
    x, y, yaw = case.start
    t_map_cam = camera_pose(Pose2D(x=x, y=y, yaw=yaw), world.camera.mount)
    transform = transform_of(t_map_cam)
    robot = t_map_cam[:2, 3]
    renderer = Renderer(world, seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(frames):
        frame = renderer.render(t_map_cam)
        seen = [o for o in frame.visible if o.label == case.target]
        if not seen:
            raise SystemExit(f"{case.name}: no {case.target!r} in view from {case.start}")
        target = max(seen, key=lambda o: o.pixel_count)
        truth = surface_centre(frame, target, world, t_map_cam)
        line = truth - robot
        ideal = truth - case.standoff * line / np.linalg.norm(line)
        box = jittered(target.bbox, jitter, rng)
        errors: dict[GroundingMethod, tuple[float, float] | None] = {}
        for method in METHODS:
            query = GoalQuery(
                request_id=case.name,
                label=case.target,
                bbox=box,
                intrinsics=k,
                camera_to_map=transform,
                method=method,
                standoff_m=case.standoff,
            )
            try:
                estimate: GoalEstimate = estimate_goal(frame.depth, query, params)
            except GroundingError:
                errors[method] = None
                continue
            est_target = np.array([estimate.target.x, estimate.target.y])
            est_goal = np.array([estimate.goal.position.x, estimate.goal.position.y])
            errors[method] = (
                float(np.linalg.norm(est_target - truth)),
                float(np.linalg.norm(est_goal - ideal)),
            )
        yield Sample(case.name, float(np.linalg.norm(line)), errors)


def column(samples: list[Sample], method: GroundingMethod, index: int) -> list[float]:
    """Return one error of one method over the samples where it gave a goal."""
    return [e[index] for s in samples if (e := s.errors[method]) is not None]


def fmt(values: list[float], how: str = "median") -> str:
    """Format a median (or mean) of errors, or '-' when there are none."""
    if not values:
        return "   -  "
    value = statistics.median(values) if how == "median" else statistics.fmean(values)
    return f"{value:6.3f}"


def main() -> None:
    """Print per-case and per-range errors of both methods, and the issue's targets."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=8, help="noise draws per case")
    parser.add_argument("--jitter", type=float, default=0.0, help="box edge jitter (share)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    params = GroundingParameters()
    every: list[Sample] = []
    print(
        f"frames per case {args.frames}, box jitter {args.jitter:g}, seed {args.seed}; "
        "medians over frames, metres; fail = frames without a goal"
    )
    print(
        f"{'case':<18} {'range':>6}  {'target paper':>12} {'robust':>7}  "
        f"{'goal paper':>10} {'robust':>7}  {'fail p/r':>8}"
    )
    for case in cases(params):
        samples = list(run_case(case, args.frames, args.jitter, args.seed, params))
        every += samples
        fails = [sum(s.errors[m] is None for s in samples) for m in METHODS]
        print(
            f"{case.name:<18} {statistics.median(s.range_m for s in samples):6.2f}  "
            f"{fmt(column(samples, METHODS[0], 0)):>12} {fmt(column(samples, METHODS[1], 0)):>7}  "
            f"{fmt(column(samples, METHODS[0], 1)):>10} {fmt(column(samples, METHODS[1], 1)):>7}  "
            f"{fails[0]:>4}/{fails[1]:<3}"
        )
    print()
    print(
        f"{'range (m)':<12} {'n':>4}  {'target median p/r':>18}  {'goal median p/r':>16}  "
        f"{'goal mean p/r':>14}  {'robust/paper goal':>17}"
    )
    for lo, hi in RANGE_BINS:
        group = [s for s in every if lo <= s.range_m < hi]
        if not group:
            continue
        both = [s for s in group if all(s.errors[m] is not None for m in METHODS)]
        paper, robust = (column(both, m, 1) for m in METHODS)
        ratio = statistics.fmean(robust) / max(statistics.fmean(paper), 1e-9)
        target = [fmt(column(group, m, 0)) for m in METHODS]
        goal = [fmt(column(group, m, 1)) for m in METHODS]
        mean = [fmt(column(group, m, 1), "mean") for m in METHODS]
        print(
            f"{lo:4.1f}-{hi:<7.1f} {len(group):>4}  {target[0]} / {target[1]}  "
            f"{goal[0]} / {goal[1]}  {mean[0]}/{mean[1]}  {ratio:17.2f}"
        )
    both = [s for s in every if all(s.errors[m] is not None for m in METHODS)]
    paper_goal = column(both, METHODS[0], 1)
    robust_goal = column(both, METHODS[1], 1)
    at_5 = [s for s in every if 4.0 <= s.range_m < 6.0]
    at_18 = [s for s in every if 16.0 <= s.range_m < 20.0]
    print()
    print(
        f"all {len(every)} frames: goal error mean paper {statistics.fmean(paper_goal):.3f} m, "
        f"robust {statistics.fmean(robust_goal):.3f} m (ratio "
        f"{statistics.fmean(robust_goal) / statistics.fmean(paper_goal):.2f}); median paper "
        f"{statistics.median(paper_goal):.3f} m, robust {statistics.median(robust_goal):.3f} m"
    )
    print(
        "targets for robust: target error median at 4-6 m "
        f"{fmt(column(at_5, METHODS[1], 0)).strip()} m (<= 0.10), at 16-20 m "
        f"{fmt(column(at_18, METHODS[1], 0)).strip()} m (<= 0.30); goal error <= half of paper's: "
        f"mean ratio {statistics.fmean(robust_goal) / statistics.fmean(paper_goal):.2f}, "
        f"median ratio {statistics.median(robust_goal) / statistics.median(paper_goal):.2f}"
    )


if __name__ == "__main__":
    main()
