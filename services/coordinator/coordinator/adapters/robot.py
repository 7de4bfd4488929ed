"""One robot as the coordinator sees it: sensor intake from its bridge keys, and its requests.

Subscribes to the colour (raw, or image_transport's ``/compressed``) and aligned depth images,
camera_info, /tf and /tf_static (CDR), and queries the latched ones (tf_static, camera_info)
once at start, since the robot side serves the latest sample on the same key. Also subscribes
once to the navigator's progress and result of all the robot's navigations, and hands each to
the request that waits for it: a subscription per request would be declared to, and undeclared
from, every Zenoh session in the system.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from pydantic import ValidationError

from coordinator.config import CoordinatorSettings
from coordinator.core.book import RequestBook
from coordinator.core.frames import (
    COLOR_ENCODINGS,
    DEPTH_ENCODINGS,
    FrameStore,
    read_compressed,
    read_image,
)
from coordinator.core.tf import TfBuffer, TfError
from shared import keys
from shared.action import cancel_goal_values, status_of
from shared.bus import Bus, Sample, fetch_latched
from shared.messages import NavProgress, NavResult, Pose2D, Quaternion, RobotStatus, decode
from shared.ros.cdr import GoalStatusRecord, read_goal_statuses, read_tf
from shared.ros.codec import CAMERA_INFO, CANCEL_GOAL_REQUEST, CANCEL_GOAL_RESPONSE, RosCodec
from shared.ros.codes import GoalStatus
from shared.ros.convert import intrinsics_from_camera_info, quaternion_to_yaw
from shared.runtime import Handles
from shared.settings import RobotConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RobotGoalStatus:
    """The robot's own action server on a goal: its status (None: the server does not list it)."""

    status: GoalStatus | None


@dataclass(frozen=True)
class NavigatorChange:
    """A navigator instance appeared (``alive``) or went away."""

    alive: bool


NavMessage = NavProgress | NavResult | RobotGoalStatus | NavigatorChange | None
"""What a navigation waits on: the navigator's messages, the robot's status of the goal, news
of the navigators, or None on a cancel or the request's end."""


class NavMailbox:
    """A robot's navigation news, sorted by request: the navigator's progress and results, and
    the robot's own action status of each followed goal (the truth when the navigator is gone)."""

    def __init__(self, robot: str) -> None:
        self.robot = robot
        self._lock = threading.Lock()
        self._inboxes: dict[str, queue.SimpleQueue[NavMessage]] = {}
        self._goals: dict[bytes, str] = {}
        """Goal id -> the request following it."""
        self._seen: dict[bytes, GoalStatus | None] = {}
        """The last status of each followed goal handed to its request."""
        self._statuses: list[GoalStatusRecord] | None = None
        """The robot's latest GoalStatusArray (None: none received yet)."""

    @contextmanager
    def inbox(self, request_id: str) -> Iterator[queue.SimpleQueue[NavMessage]]:
        """Receive ``request_id``'s messages while the context is open."""
        box: queue.SimpleQueue[NavMessage] = queue.SimpleQueue()
        with self._lock:
            self._inboxes[request_id] = box
        try:
            yield box
        finally:
            with self._lock:
                self._inboxes.pop(request_id, None)
                for goal in [g for g, rid in self._goals.items() if rid == request_id]:
                    del self._goals[goal]
                    self._seen.pop(goal, None)

    def watch_goal(self, request_id: str, goal_id: bytes) -> None:
        """Hand ``request_id`` the robot's status of ``goal_id`` on each change (and now)."""
        with self._lock:
            self._goals[goal_id] = request_id
            self._seen.pop(goal_id, None)
            known = self._statuses
        if known is not None:
            self._route(known)

    def goal_status(self, goal_id: bytes) -> GoalStatus | None:
        """Return the latest status the robot published for ``goal_id`` (None: unknown)."""
        with self._lock:
            statuses = self._statuses
        return None if statuses is None else status_of(statuses, goal_id)

    def on_status(self, sample: Sample) -> None:
        """Take the robot's ``GoalStatusArray`` (the action's ``status`` publication)."""
        try:
            statuses = read_goal_statuses(sample.payload)
        except ValueError as exc:
            log.warning("%s: unreadable action status on %s: %s", self.robot, sample.key, exc)
            return
        self._route(statuses)

    def on_navigator(self, alive: bool) -> None:
        """Tell every followed navigation that a navigator came or went."""
        with self._lock:
            boxes = list(self._inboxes.values())
        for box in boxes:
            box.put(NavigatorChange(alive=alive))

    def _route(self, statuses: list[GoalStatusRecord]) -> None:
        deliveries: list[tuple[queue.SimpleQueue[NavMessage], GoalStatus | None]] = []
        with self._lock:
            self._statuses = statuses
            for goal, request_id in self._goals.items():
                status = status_of(statuses, goal)
                if goal in self._seen and self._seen[goal] == status:
                    continue
                self._seen[goal] = status
                box = self._inboxes.get(request_id)
                if box is not None:
                    deliveries.append((box, status))
        for box, status in deliveries:
            box.put(RobotGoalStatus(status=status))

    def on_progress(self, sample: Sample) -> None:
        """Deliver a ``nav_progress`` sample."""
        self._deliver(sample, NavProgress)

    def on_result(self, sample: Sample) -> None:
        """Deliver a ``nav_result`` sample."""
        self._deliver(sample, NavResult)

    def _deliver(self, sample: Sample, model: type[NavProgress] | type[NavResult]) -> None:
        try:
            request_id = keys.nav_request_id(sample.key)
            message = decode(model, sample.payload)
            if message.request_id != request_id:
                raise ValueError(f"it is for request {message.request_id!r}")
        except (ValueError, ValidationError) as exc:
            log.warning("%s: unreadable %s on %s: %s", self.robot, model.__name__, sample.key, exc)
            return
        with self._lock:
            box = self._inboxes.get(request_id)
        if box is None:
            # A navigation no request follows any more (it ended, or this coordinator restarted).
            log.debug(
                "%s: %s of request %s, which nobody follows", self.robot, model.__name__, request_id
            )
            return
        box.put(message)


class RobotLink:
    """A robot's latest frames, camera intrinsics, TF buffer and request book."""

    def __init__(self, bus: Bus, config: RobotConfig, settings: CoordinatorSettings) -> None:
        self.config = config
        self.name = config.name
        self.codec = RosCodec(config.ros_distro)
        self.tf = TfBuffer(history_s=settings.tf_history_s, tolerance_s=settings.tf_max_age_s)
        self.frames = FrameStore(sync_tolerance_s=settings.frame_sync_tolerance_s)
        self.book = RequestBook(
            config.name, journal_size=settings.journal_size, policy=settings.busy_policy
        )
        self._bus = bus
        self._settings = settings
        self.nav = NavMailbox(config.name)
        self.action = keys.action_keys(config.bridge_namespace, config.topics.navigate_to_pose)
        """The robot's NavigateToPose action keys: the coordinator cancels and reads status."""
        self._handles = Handles()
        self._failing: set[str] = set()

    def key(self, ros_name: str) -> str:
        """Return the bridge key of one of the robot's ROS names."""
        return keys.ros_key(self.config.bridge_namespace, ros_name)

    def start(self) -> None:
        """Subscribe to the robot's sensor and navigation keys; fetch the latched topics once."""
        topics = self.config.topics
        inputs: list[tuple[str, Callable[[Sample], None]]] = [
            (self.config.color_topic, self._on_color),
            (topics.depth_image, self._on_depth),
            (topics.camera_info, self._on_camera_info),
            (topics.tf, self._on_tf),
            (topics.tf_static, self._on_tf_static),
        ]
        for name, callback in inputs:
            self._handles.add(self._bus.subscribe(self.key(name), callback))
        self._handles.add(
            self._bus.subscribe(keys.nav_progress(self.name, keys.ANY), self.nav.on_progress),
            self._bus.subscribe(keys.nav_result(self.name, keys.ANY), self.nav.on_result),
            self._bus.subscribe(self.action.status, self.nav.on_status),
        )
        for key, callback in (
            (self.key(topics.tf_static), self._on_tf_static),
            (self.key(topics.camera_info), self._on_camera_info),
            (self.action.status, self.nav.on_status),
        ):
            replies = fetch_latched(self._bus, key, timeout=self._settings.startup_query_timeout_s)
            for reply in replies:
                callback(Sample(key=reply.key, payload=reply.payload))
            if not replies:
                log.info(
                    "%s: no latched sample on %s yet; waiting for its publication", self.name, key
                )

    def refresh_goal_status(self, goal_id: bytes, *, timeout: float) -> GoalStatus | None:
        """Ask the robot's action server for its latest status list; return ``goal_id``'s."""
        for reply in fetch_latched(self._bus, self.action.status, timeout=timeout):
            self.nav.on_status(Sample(key=reply.key, payload=reply.payload))
        return self.nav.goal_status(goal_id)

    def cancel_at_robot(self, goal_id: bytes, *, timeout: float) -> str:
        """Ask the robot's action server itself to cancel ``goal_id``; return what it said.

        For when the navigator cannot: a cancel only ever stops the robot.
        """
        request = self.codec.encode(
            self.codec.build(CANCEL_GOAL_REQUEST, cancel_goal_values(goal_id))
        )
        replies = self._bus.query(self.action.cancel_goal, request, timeout=timeout)
        reply = next((r for r in replies if r.ok), None)
        if reply is None:
            return f"the robot's action server did not answer the cancel within {timeout:g} s"
        try:
            code = int(self.codec.decode(reply.payload, CANCEL_GOAL_RESPONSE).return_code)
        except ValueError as exc:
            return f"unreadable cancel answer from the robot: {exc}"
        return "the robot is canceling the goal" if code == 0 else f"the robot answered {code}"

    def close(self) -> None:
        """Undeclare the subscriptions."""
        self._handles.close()

    def status(self) -> RobotStatus:
        """Return what is known of the robot now."""
        latest = self.frames.latest()
        try:
            base = self.tf.lookup(self.config.map_frame, self.config.base_frame)
            x, y, _ = base.translation
            qx, qy, qz, qw = base.rotation
            pose: Pose2D | None = Pose2D(
                frame_id=self.config.map_frame,
                x=x,
                y=y,
                yaw=quaternion_to_yaw(Quaternion(x=qx, y=qy, z=qz, w=qw)),
            )
        except TfError:
            pose = None
        active = self.book.active()
        return RobotStatus(
            robot=self.name,
            frames_ok=self.frames.fresh(self._settings.frame_max_age_s) is not None,
            last_frame_stamp=latest.stamp if latest is not None else None,
            pose=pose,
            active_request=active.request_id if active is not None else None,
        )

    # ------------------------------------------------------------ intake

    def _on_color(self, sample: Sample) -> None:
        try:
            if self.config.color_compressed:
                image = read_compressed(self.codec, sample.payload, time.monotonic())
            else:
                image = read_image(self.codec, sample.payload, time.monotonic(), COLOR_ENCODINGS)
        except ValueError as exc:
            self._refused("color", sample.key, exc)
            return
        self._accepted("color")
        self.frames.add_color(image)

    def _on_depth(self, sample: Sample) -> None:
        try:
            image = read_image(self.codec, sample.payload, time.monotonic(), DEPTH_ENCODINGS)
        except ValueError as exc:
            self._refused("depth", sample.key, exc)
            return
        self._accepted("depth")
        self.frames.add_depth(image)

    def _on_camera_info(self, sample: Sample) -> None:
        try:
            intrinsics = intrinsics_from_camera_info(self.codec.decode(sample.payload, CAMERA_INFO))
            # Frame names are compared with the images' (and TF's), which drop a leading "/".
            intrinsics = intrinsics.model_copy(update={"frame_id": intrinsics.frame_id.lstrip("/")})
        except (ValueError, ValidationError) as exc:
            self._refused("camera_info", sample.key, exc)
            return
        self._accepted("camera_info")
        self.frames.set_intrinsics(intrinsics)

    def _on_tf(self, sample: Sample) -> None:
        self._add_tf(sample, static=False)

    def _on_tf_static(self, sample: Sample) -> None:
        self._add_tf(sample, static=True)

    def _add_tf(self, sample: Sample, *, static: bool) -> None:
        stream = "tf_static" if static else "tf"
        try:
            items = read_tf(sample.payload)
        except ValueError as exc:
            self._refused(stream, sample.key, exc)
            return
        for stamp, parent, child, translation, rotation in items:
            try:
                self.tf.add_parts(stamp, parent, child, translation, rotation, static=static)
            except ValueError as exc:
                self._refused(stream, sample.key, exc)
                return
        self._accepted(stream)

    def _refused(self, stream: str, key: str, exc: Exception) -> None:
        if stream in ("color", "depth", "camera_info"):
            self.frames.note_problem(stream, str(exc))
        # Sensors stream at 30 Hz: warn when a stream turns bad, not on every sample.
        if stream not in self._failing:
            self._failing.add(stream)
            log.warning("%s: refusing %s samples on %s: %s", self.name, stream, key, exc)

    def _accepted(self, stream: str) -> None:
        if stream in self._failing:
            self._failing.discard(stream)
            log.info("%s: %s samples are readable again", self.name, stream)
