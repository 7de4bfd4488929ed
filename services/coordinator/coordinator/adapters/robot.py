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

from pydantic import ValidationError

from coordinator.config import CoordinatorSettings
from coordinator.core.frames import (
    COLOR_ENCODINGS,
    DEPTH_ENCODINGS,
    FrameStore,
    read_compressed,
    read_image,
)
from coordinator.core.lifecycle import RequestBook
from coordinator.core.tf import TfBuffer, TfError
from shared import keys
from shared.bus import Bus, Closeable, Sample, fetch_latched
from shared.messages import NavProgress, NavResult, Pose2D, Quaternion, RobotStatus, decode
from shared.ros import (
    CAMERA_INFO,
    RosCodec,
    intrinsics_from_camera_info,
    quaternion_to_yaw,
    read_tf,
)
from shared.settings import RobotConfig

log = logging.getLogger(__name__)

NavMessage = NavProgress | NavResult | None
"""What a navigation waits on: the navigator's messages, or None on a cancel or its end."""


class NavMailbox:
    """The navigator's progress and result messages of one robot, sorted by request."""

    def __init__(self, robot: str) -> None:
        self.robot = robot
        self._lock = threading.Lock()
        self._inboxes: dict[str, queue.SimpleQueue[NavMessage]] = {}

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
        self._handles: list[Closeable] = []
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
            self._handles.append(self._bus.subscribe(self.key(name), callback))
        self._handles += [
            self._bus.subscribe(keys.nav_progress(self.name, keys.ANY), self.nav.on_progress),
            self._bus.subscribe(keys.nav_result(self.name, keys.ANY), self.nav.on_result),
        ]
        for name, callback in (
            (topics.tf_static, self._on_tf_static),
            (topics.camera_info, self._on_camera_info),
        ):
            key = self.key(name)
            replies = fetch_latched(self._bus, key, timeout=self._settings.startup_query_timeout_s)
            for reply in replies:
                callback(Sample(key=reply.key, payload=reply.payload))
            if not replies:
                log.info(
                    "%s: no latched sample on %s yet; waiting for its publication", self.name, key
                )

    def close(self) -> None:
        """Undeclare the subscriptions."""
        for handle in self._handles:
            handle.close()
        self._handles.clear()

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
