"""Measure the simulator's frame cost on ONE core, for every shipped world (or the ones named).

Per world: the render alone (RGB, sensor depth with the world's noise model, segmentation,
visible objects) and a whole camera tick (render + CDR encoding of the colour and 16UC1 depth
images + the ground-truth record), over poses that turn a full circle around the world's start
pose (so every direction of the world is seen) while moving on a 0.3 m circle. Both the wall
time and the CPU time of each frame are measured: on a busy machine the wall time includes waiting
for the core, the CPU time (``time.thread_time``) is what one frame costs the core.

Run: ``.venv/bin/python bench/sim_render.py [world ...] [--frames N]``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

from shared.messages import Pose2D
from shared.ros.codec import RosCodec
from shared.ros.convert import now_stamp
from shared.ros.images import depth_image, rgb_image
from sim_robot.core.camera import OPTICAL_FRAME, camera_pose
from sim_robot.core.render import Renderer
from sim_robot.core.world import available_worlds, load_world


def _pin_to_one_core() -> str:
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity here)"
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return f"pinned to core {core}"


def bench_world(name: str, frames: int, codec: RosCodec) -> None:
    """Print render and whole-tick timings for one world."""
    world = load_world(name)
    renderer = Renderer(world)
    start = world.robot.start
    poses = [
        Pose2D(
            x=start.x + 0.3 * math.cos(a),
            y=start.y + 0.3 * math.sin(a),
            yaw=start.yaw + a,
        )
        for a in (2 * math.pi * i / frames for i in range(frames))
    ]
    renderer.render(camera_pose(poses[0], world.camera.mount))  # warm-up
    wall: dict[str, list[float]] = {"render": [], "render+encode+gt": []}
    cpu: dict[str, list[float]] = {"render": [], "render+encode+gt": []}
    for pose in poses:
        w0, c0 = time.perf_counter(), time.thread_time()
        frame = renderer.render(camera_pose(pose, world.camera.mount))
        w1, c1 = time.perf_counter(), time.thread_time()
        stamp = now_stamp()
        codec.encode(rgb_image(codec, frame.rgb, stamp, OPTICAL_FRAME))
        codec.encode(depth_image(codec, frame.depth, stamp, OPTICAL_FRAME, "16UC1"))
        frame.ground_truth(time.time())
        w2, c2 = time.perf_counter(), time.thread_time()
        wall["render"].append(w1 - w0)
        wall["render+encode+gt"].append(w2 - w0)
        cpu["render"].append(c1 - c0)
        cpu["render+encode+gt"].append(c2 - c0)
    size = f"{world.camera.width}x{world.camera.height}"
    noise = "realsense noise" if world.camera.noise is not None else "ideal depth"
    for label in wall:
        median = statistics.median(wall[label])
        p90 = statistics.quantiles(wall[label], n=10)[-1]
        cpu_median = statistics.median(cpu[label])
        print(  # noqa: T201 - a benchmark prints its figures
            f"{name:<20} {size} {noise:<15} {label:<17} wall median {median * 1e3:5.1f} ms "
            f"(p90 {p90 * 1e3:5.1f}) -> {1 / median:5.1f} frames/s | cpu median "
            f"{cpu_median * 1e3:5.1f} ms -> {1 / cpu_median:5.1f} frames/s"
        )


def main() -> None:
    """Benchmark the named worlds (default: every shipped world) on one core."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("worlds", nargs="*", help="world names or YAML paths (default: all)")
    parser.add_argument("--frames", type=int, default=60, help="frames per world")
    args = parser.parse_args()
    print(f"one core: {_pin_to_one_core()}")  # noqa: T201
    codec = RosCodec()
    for name in args.worlds or available_worlds():
        bench_world(name, args.frames, codec)


if __name__ == "__main__":
    main()
