"""One simulated robot: its ROS side through a :class:`RosLink`, the simulator's keys on the bus.

ROS side (CDR, by ROS name; on the bridge's Zenoh keys or as a ROS 2 node on DDS, see
``ros_link``): colour + aligned depth images (same stamp) at ``frame_rate``; /tf (map → odom,
odom → base_link) at ``tf_rate``; /tf_static, camera_info and the map, latched, every second;
NavigateToPose's and Spin's action servers (:class:`ActionServers`, ``adapters/actions.py``),
their feedback at 10 Hz; the global path on /plan (``nav_msgs/Path``, from the robot
on) at each new plan and every second while a goal executes, as Nav2's planner server does.
Rates are in wall-clock time, every stamp is simulated time (:class:`SimClock`). On the bus,
whatever the link: publishes its pose as :class:`SimRobotState` and treats every other robot's
(from this process or another) as an obstacle and draws it in its images; serves
``keys.sim_pose`` to place the robot. Three
threads: motion (steps the NavCore, publishes TF, feedback, status, state), planner (computes
the paths the NavCore asks for, :class:`PlanWorker`: a long plan never holds the motion up) and
camera (renders and publishes frames).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import simplejpeg
from pydantic import ValidationError

from shared import keys
from shared.bus import Bus, Closeable, Query, publish_model, reply_error, reply_model
from shared.messages import ErrorCode, Pose2D, SimHideObjects, SimRobotState, SimSetPose, decode
from shared.ros.codec import (
    CAMERA_INFO,
    COMPRESSED_IMAGE,
    IMAGE,
    OCCUPANCY_GRID,
    PATH,
    TF_MESSAGE,
    RosCodec,
)
from shared.ros.codes import GoalStatus
from shared.ros.convert import path_message, seconds_to_stamp, tf_message
from shared.ros.images import compressed_image, depth_image, rgb_image
from shared.settings import RobotConfig
from sim_robot.adapters.actions import ActionServers
from sim_robot.adapters.plan_worker import PlanWorker
from sim_robot.adapters.priority import lower_this_thread
from sim_robot.adapters.ros_link import RosLink, ZenohRosLink
from sim_robot.adapters.roster import Roster
from sim_robot.core.camera import (
    OPTICAL_FRAME,
    camera_info_values,
    camera_pose,
    mount_transforms,
    odom_transform,
    robot_transform,
)
from sim_robot.core.clock import SimClock
from sim_robot.core.goals import NavParams, PlanOutcome, PlanRequest
from sim_robot.core.ground_truth import FrameHistory
from sim_robot.core.mapping import OccupancyMap, occupancy_grid_values
from sim_robot.core.nav import NavCore
from sim_robot.core.planner import Circle, Planner
from sim_robot.core.render import Renderer
from sim_robot.core.world import World

log = logging.getLogger(__name__)

LATCHED_PERIOD_S = 1.0
FEEDBACK_PERIOD_S = 0.1
PLAN_PERIOD_S = 1.0
"""Nav2's default behaviour tree re-plans (and its planner publishes ``plan``) at 1 Hz."""
JPEG_QUALITY = 90
"""image_transport's default ``jpeg_quality`` is 95; 90 is what the vlm proxy sends itself."""
COMPRESSED_FORMAT = "rgb8; jpeg compressed bgr8"
"""The ``format`` image_transport's compressed plugin writes for an rgb8 source."""


@dataclass(frozen=True)
class RobotNodeConfig:
    """What one simulated robot is: its names and topics, world and start, map, clock, rates."""

    robot: RobotConfig
    world: World
    start: Pose2D
    grid: OccupancyMap
    """The world's occupancy grid (one per process, shared by its robots)."""
    clock: SimClock
    frame_rate: float
    tf_rate: float
    nav: NavParams = field(default_factory=NavParams)
    depth_encoding: str = "16UC1"
    result_timeout_s: float = 3600.0
    noise_seed: int | None = None
    """The depth noise's seed (None: the world camera's own)."""
    camera_phase: float = 0.0
    """Where in the frame period (0–1) the camera's frames fall after the first."""
    background_nice: int = 0
    """How much lower (nice) its motion, camera and planner threads run than the process
    (``adapters/priority.py``)."""


class RobotNode:
    """A simulated robot: renders, publishes sensors, TF and map, and serves NavigateToPose.

    ``link`` carries its ROS side (default: the bridge's keys on ``bus``); the node owns it.
    ``planner``: the global planner on the config's grid (default: one with ``nav``'s costs).
    ``roster``: the other robots, listened to by its owner (default: the node's own).
    """

    def __init__(
        self,
        bus: Bus,
        config: RobotNodeConfig,
        *,
        link: RosLink | None = None,
        planner: Planner | None = None,
        roster: Roster | None = None,
    ) -> None:
        robot, clock = config.robot, config.clock
        self.robot = robot
        self.history = FrameHistory()
        self.clock = clock
        self._bus = bus
        self.link: RosLink = link if link is not None else ZenohRosLink(bus, robot.bridge_namespace)
        self._world = config.world
        self._codec = RosCodec(robot.ros_distro)
        self._renderer = Renderer(config.world, seed=config.noise_seed)
        self._frame_period = 1.0 / config.frame_rate
        self._camera_skew = (config.camera_phase % 1.0) * self._frame_period
        self._tf_period = 1.0 / config.tf_rate
        self._depth_encoding = config.depth_encoding
        self.nav = NavCore(
            config.start,
            config.grid,
            config.nav,
            map_frame=robot.map_frame,
            defer_plans=True,
            planner=planner,
        )
        # Guards `nav`; notified whenever a goal may have ended.
        self._cond = threading.Condition()
        self._background_nice = config.background_nice
        self._planner = PlanWorker(
            self.nav.planner,
            self._on_plan,
            name=f"sim-{robot.name}-planner",
            nice=config.background_nice,
        )
        # The pose and stamp of the last /tf, replaced whole (no lock): the camera renders from
        # it without waiting for a motion tick.
        self._view: tuple[Pose2D, float] = (self.nav.pose, clock.now())
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._handles: list[Closeable] = []
        self._started_stamp = seconds_to_stamp(clock.now())
        self._own_roster = roster is None
        self._roster = roster if roster is not None else Roster()

        # The keys this robot's ROS side has on Zenoh: its own in "zenoh" mode, its bridge's
        # (run with --namespace /<namespace>) in "dds" mode.
        ns, topics = robot.bridge_namespace, robot.topics
        self.color_key = keys.ros_key(ns, topics.color_image)
        self.depth_key = keys.ros_key(ns, topics.depth_image)
        self.info_key = keys.ros_key(ns, topics.camera_info)
        self.tf_key = keys.ros_key(ns, topics.tf)
        self.tf_static_key = keys.ros_key(ns, topics.tf_static)
        self.map_key = keys.ros_key(ns, topics.map)
        self.action = keys.action_keys(ns, topics.navigate_to_pose)
        self.state_key = keys.sim_robot_state(robot.name)
        self.place_key = keys.sim_pose(robot.name)
        self._map_payload = self._codec.encode(
            self._codec.build(
                OCCUPANCY_GRID,
                occupancy_grid_values(config.grid, robot.map_frame, self._started_stamp),
            )
        )
        publisher = self.link.publisher
        self._publish_color = publisher(topics.color_image, IMAGE)
        # As a camera driver with image_transport's compressed plugin, when langnav reads it.
        self._publish_compressed = (
            publisher(robot.color_topic, COMPRESSED_IMAGE) if robot.color_compressed else None
        )
        self._publish_depth = publisher(topics.depth_image, IMAGE)
        self._publish_info = publisher(topics.camera_info, CAMERA_INFO, latched=True)
        self._publish_tf = publisher(topics.tf, TF_MESSAGE)
        self._publish_tf_static = publisher(topics.tf_static, TF_MESSAGE, latched=True)
        self._publish_map = publisher(topics.map, OCCUPANCY_GRID, latched=True)
        self._publish_plan = publisher(topics.plan, PATH)
        self._actions = ActionServers(
            self.link, self._codec, robot, self.nav, self._cond, clock, config.result_timeout_s
        )

    # ------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Declare the services and subscriptions, then start the motion and camera threads."""
        self._publish_latched()
        self._actions.serve()
        self._handles = [
            self._bus.serve(self.place_key, self._on_place),
            self._bus.serve(keys.sim_hide(self.robot.name), self._on_hide),
        ]
        if self._own_roster:
            self._handles.append(self._roster.listen(self._bus))
        self._actions.publish_status()
        self._planner.start()
        for name, target in (("motion", self._motion_loop), ("camera", self._camera_loop)):
            thread = threading.Thread(
                target=target, name=f"sim-{self.robot.name}-{name}", daemon=True
            )
            thread.start()
            self._threads.append(thread)
        log.info(
            "robot %s up on %s: images on %s, action %s",
            self.robot.name,
            self.link.description,
            self.robot.topics.color_image,
            self.robot.topics.navigate_to_pose,
        )

    def close(self, timeout: float = 5.0) -> None:
        """Abort unfinished goals (answering waiting get_result queries) and stop the threads."""
        self._actions.shutdown("the simulator is shutting down")
        self._stop.set()
        deadline = time.monotonic() + timeout
        self._planner.close(timeout)
        for thread in self._threads:
            thread.join(max(0.0, deadline - time.monotonic()))
            if thread.is_alive():
                log.warning("thread %s did not stop within %.1f s", thread.name, timeout)
        self._actions.publish_status()
        for handle in self._handles:
            handle.close()
        self._handles = []
        self.link.close()

    # ------------------------------------------------------------ other robots

    def others(self) -> list[SimRobotState]:
        """Return the other simulated robots heard of recently."""
        return self._roster.others(self.robot.name)

    def _obstacles(self) -> list[Circle]:
        return [
            Circle(f"robot {s.robot}", s.pose.x, s.pose.y, s.radius)
            for s in self.others()
            if s.pose.frame_id == self.robot.map_frame
        ]

    # ------------------------------------------------------------ loops

    def _run_every(self, period: float, tick: Callable[[], None], skew: float = 0.0) -> None:
        """Run ``tick`` now, then every ``period``, the second time ``skew`` later (on a motion
        or camera thread, at the robot's ``background_nice``)."""
        lower_this_thread(self._background_nice)
        next_at = time.monotonic()
        while not self._stop.wait(max(0.0, next_at - time.monotonic())):
            try:
                tick()
            except Exception:
                # One bad tick must not kill the robot; the next one may well succeed.
                log.exception("robot %s: simulation tick failed", self.robot.name)
            next_at += period + skew
            skew = 0.0
            now = time.monotonic()
            if next_at < now:  # fell behind: skip ahead rather than burst
                next_at = now + period

    def _motion_loop(self) -> None:
        last = self.clock.now()
        next_latched = time.monotonic() + LATCHED_PERIOD_S
        next_feedback = time.monotonic()
        next_plan = time.monotonic()
        planned: object = None

        def tick() -> None:
            nonlocal last, next_latched, next_feedback, next_plan, planned
            obstacles = self._obstacles()
            wall = time.monotonic()
            with self._cond:
                now = self.clock.now()
                self.nav.obstacles = obstacles
                self.nav.step(now - last)
                # Each tick: a goal canceled, preempted or placed between ticks stops its plan
                # within one tick, and finish_plan discards a result the core no longer awaits.
                self._planner.want(self.nav.awaited_plan)
                pose = self.nav.pose
                feedback = spin_feedback = None
                plan = None
                active = self.nav.active
                if active is not None and active.status == GoalStatus.EXECUTING:
                    if wall >= next_feedback:
                        feedback = self.nav.feedback()
                        spin_feedback = self.nav.spin_feedback()
                        # On the beat (every other tick at 20 Hz), but never a burst.
                        next_feedback = max(next_feedback + FEEDBACK_PERIOD_S, wall)
                    if active.path is not None and (
                        active.path is not planned or wall >= next_plan
                    ):
                        planned, next_plan = active.path, wall + PLAN_PERIOD_S
                        # From the robot on, as a re-plan from where it is would be.
                        plan = active.path.points[active.path_index :]
                self._view = (pose, now)
                self._cond.notify_all()
            last = now
            stamp = seconds_to_stamp(now)
            tf = tf_message(
                self._codec,
                [
                    (stamp, odom_transform(self.robot.map_frame)),
                    (stamp, robot_transform(pose, self.robot.base_frame)),
                ],
            )
            self._publish_tf(self._codec.encode(tf))
            publish_model(
                self._bus,
                self.state_key,
                SimRobotState(
                    robot=self.robot.name,
                    pose=pose,
                    radius=self.nav.params.robot_radius,
                    stamp=now,
                ),
                reliable=False,  # sent every tick: the next one supersedes it
            )
            if feedback is not None:
                self._actions.publish_feedback(feedback, stamp)
            if plan is not None:
                points = [(pose.x, pose.y), *((float(x), float(y)) for x, y in plan)]
                path = path_message(self._codec, points, stamp, self.robot.map_frame)
                self._publish_plan(self._codec.encode(path))
            if spin_feedback is not None:
                self._actions.publish_spin_feedback(*spin_feedback)
            self._actions.publish_status()
            if wall >= next_latched:
                next_latched = wall + LATCHED_PERIOD_S
                self._publish_latched()

        self._run_every(self._tf_period, tick)

    def _on_plan(self, request: PlanRequest, outcome: PlanOutcome) -> None:
        with self._cond:
            used = self.nav.finish_plan(request, outcome)
            self._cond.notify_all()
        if not used:
            log.debug("robot %s: stale plan %d discarded", self.robot.name, request.seq)

    def _camera_loop(self) -> None:
        mount = self._world.camera.mount

        def tick() -> None:
            others = [s.pose for s in self.others() if s.pose.frame_id == self.robot.map_frame]
            pose, stamp_s = self._view
            frame = self._renderer.render(camera_pose(pose, mount), others)
            stamp = seconds_to_stamp(stamp_s)
            color = rgb_image(self._codec, frame.rgb, stamp, OPTICAL_FRAME)
            depth = depth_image(
                self._codec, frame.depth, stamp, OPTICAL_FRAME, self._depth_encoding
            )
            # Recorded before publishing: the VLM server may be asked about it right away.
            self.history.add(frame.ground_truth(stamp_s))
            self._publish_color(self._codec.encode(color))
            if self._publish_compressed is not None:
                self._publish_compressed(self._codec.encode(self._compressed(frame.rgb, stamp)))
            self._publish_depth(self._codec.encode(depth))

        self._run_every(self._frame_period, tick, self._camera_skew)

    def _compressed(self, rgb: np.ndarray, stamp: dict[str, int]) -> Any:
        jpeg = simplejpeg.encode_jpeg(
            rgb, quality=JPEG_QUALITY, colorspace="RGB", colorsubsampling="420"
        )
        return compressed_image(self._codec, bytes(jpeg), COMPRESSED_FORMAT, stamp, OPTICAL_FRAME)

    # ------------------------------------------------------------ latched topics

    def _publish_latched(self) -> None:
        static = tf_message(
            self._codec,
            [
                (self._started_stamp, t)
                for t in mount_transforms(self._world.camera.mount, self.robot.base_frame)
            ],
        )
        info = self._codec.build(
            CAMERA_INFO, camera_info_values(self._world.camera, seconds_to_stamp(self.clock.now()))
        )
        self._publish_tf_static(self._codec.encode(static))
        self._publish_info(self._codec.encode(info))
        self._publish_map(self._map_payload)

    # ------------------------------------------------------------ placing the robot

    def _on_hide(self, query: Query) -> None:
        try:
            request = decode(SimHideObjects, query.payload)
        except ValidationError as exc:
            reply_error(
                query, ErrorCode.INVALID_REQUEST, f"{query.key}: not a SimHideObjects: {exc}"
            )
            return
        if request.label not in self._renderer.labels.values():
            reply_error(query, ErrorCode.INVALID_REQUEST, f"no object labelled {request.label!r}")
            return
        labels = self._renderer.hide(request.label, request.hidden)
        log.info("%s: hidden from the camera now: %s", self.robot.name, labels or "nothing")
        reply_model(
            query, SimHideObjects(label=request.label, hidden=request.hidden, labels=labels)
        )

    def _on_place(self, query: Query) -> None:
        try:
            request = decode(SimSetPose, query.payload)
        except ValidationError as exc:
            reply_error(query, ErrorCode.INVALID_REQUEST, f"{query.key}: not a SimSetPose: {exc}")
            return
        frame = request.pose.frame_id.lstrip("/")
        if frame != self.robot.map_frame:
            reply_error(
                query,
                ErrorCode.INVALID_REQUEST,
                f"{query.key}: the pose must be in {self.robot.map_frame!r}, not {frame!r}",
            )
            return
        with self._cond:
            self.nav.obstacles = self._obstacles()
            problem = self.nav.place(request.pose)
            pose = self.nav.pose
            self._cond.notify_all()
        if problem is not None:
            reply_error(
                query, ErrorCode.INVALID_REQUEST, f"cannot place {self.robot.name}: {problem}"
            )
            return
        log.info("robot %s placed at (%.2f, %.2f, %.2f)", self.robot.name, pose.x, pose.y, pose.yaw)
        reply_model(query, pose)
        self._actions.publish_status()
