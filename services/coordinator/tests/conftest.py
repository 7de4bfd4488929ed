"""Test doubles around the coordinator, on any ``Bus``, speaking the real contracts.

- ``FakeRobot``: the robot side of zenoh-bridge-ros2dds — CDR images, camera_info and TF on the
  bridge keys, with tf_static and camera_info also served as latched queryables.
- ``FakeVlm``, ``FakeGrounding``, ``FakeNavigator``: the other langnav services' queryables and
  publications, decoding what the coordinator sends (Image CDR + JSON attachments).
  ``FakeGrounding`` really back-projects the box centre with the depth, intrinsics and
  transform it is given, so a wrong frame, intrinsics or transform shows up in the goal.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coordinator.adapters.service import CoordinatorService
from coordinator.config import CoordinatorSettings
from coordinator.core.tf import RigidTransform
from shared import keys
from shared.action import goal_id_text, new_goal_id
from shared.bus import Bus, Query, Sample, publish_model, query_model, reply_error, reply_model
from shared.memory_bus import InMemoryBus
from shared.messages import (
    BBox,
    CancelReply,
    Detection,
    ErrorCode,
    ErrorInfo,
    GoalEstimate,
    GoalQuery,
    GroundingMethod,
    LocateQuery,
    LocateResult,
    NavGoal,
    NavigateAccepted,
    NavigateCommand,
    NavOutcome,
    NavProgress,
    NavResult,
    Point3,
    Pose2D,
    Quaternion,
    RequestEvent,
    RequestStage,
    RobotStatus,
    SubmitReply,
    SubmitRequest,
    Transform,
    decode,
    encode,
)
from shared.ros.codec import CAMERA_INFO, IMAGE, RosCodec
from shared.ros.convert import seconds_to_stamp, tf_message
from shared.ros.images import depth_image, image_to_array, rgb_image
from shared.settings import RobotConfig
from tooling.procs import wait_until

ROBOT = "bot1"
WAIT_S = 5.0
STAMP = 1000.0
WIDTH, HEIGHT = 64, 48
FX = FY = 50.0
CX, CY = 32.0, 24.0
OPTICAL = "camera_color_optical_frame"
S45 = math.sqrt(0.5)

SMALL_BOX = Detection(label="mailbox", bbox=BBox(x_min=0, y_min=0, x_max=8, y_max=8))
# Centred on the principal point: its ray is the optical axis.
LARGE_BOX = Detection(label="mailbox", bbox=BBox(x_min=22, y_min=14, x_max=42, y_max=34))


def transform(parent: str, child: str, xyz=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0)) -> Transform:
    return Transform(
        parent_frame=parent,
        child_frame=child,
        translation=Point3(x=xyz[0], y=xyz[1], z=xyz[2]),
        rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
    )


class FakeRobot:
    """Camera, TF and latched topics of one robot on its bridge keys.

    The TF tree: map -> odom (1, 0, 0); odom -> base_link at (2, 1, 0) facing +y (yaw 90 deg);
    base_link -> camera_link (0.1, 0, 0.3); camera_link -> optical (z forward, x right, y down).
    So the camera is at (3, 1.1, 0.3) in the map looking along +y, and a point 2 m ahead of it
    on the optical axis is at (3, 3.1, 0.3).
    """

    def __init__(self, bus: Bus, config: RobotConfig, *, latched: bool = True) -> None:
        self.bus = bus
        self.config = config
        self.codec = RosCodec(config.ros_distro)
        self._handles = []
        if latched:
            self._handles = [
                bus.serve(self.key(config.topics.tf_static), self._reply(self.tf_static_cdr)),
                bus.serve(self.key(config.topics.camera_info), self._reply(self.camera_info_cdr)),
            ]

    def key(self, ros_name: str) -> str:
        return keys.ros_key(self.config.bridge_namespace, ros_name)

    @staticmethod
    def _reply(payload: Callable[[], bytes]) -> Callable[[Query], None]:
        def handler(query: Query) -> None:
            query.reply(payload())

        return handler

    def close(self) -> None:
        for handle in self._handles:
            handle.close()

    def tf_static_cdr(self) -> bytes:
        items = [
            (seconds_to_stamp(0.0), transform("base_link", "camera_link", (0.1, 0.0, 0.3))),
            (
                seconds_to_stamp(0.0),
                transform("camera_link", OPTICAL, q=(-0.5, 0.5, -0.5, 0.5)),
            ),
        ]
        return self.codec.encode(tf_message(self.codec, items))

    def camera_info_cdr(self, width: int = WIDTH) -> bytes:
        values = {
            "header": {"stamp": seconds_to_stamp(STAMP), "frame_id": OPTICAL},
            "height": HEIGHT,
            "width": width,
            "distortion_model": "plumb_bob",
            "d": [0.0] * 5,
            "k": [FX, 0.0, CX, 0.0, FY, CY, 0.0, 0.0, 1.0],
            "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
            "p": [FX, 0.0, CX, 0.0, 0.0, FY, CY, 0.0, 0.0, 0.0, 1.0, 0.0],
        }
        return self.codec.encode(self.codec.build(CAMERA_INFO, values))

    def publish_latched(self) -> None:
        self.bus.publish(self.key(self.config.topics.tf_static), self.tf_static_cdr())
        self.bus.publish(self.key(self.config.topics.camera_info), self.camera_info_cdr())

    def publish_tf(self, stamp: float = STAMP) -> None:
        """Publish /tf around ``stamp``: the base moves 0.2 m along x in 0.1 s through (2, 1)."""
        yaw90 = (0.0, 0.0, S45, S45)
        for dt, x in ((-0.05, 1.9), (0.05, 2.1)):
            items = [
                (seconds_to_stamp(stamp + dt), transform("map", "odom", (1.0, 0.0, 0.0))),
                (
                    seconds_to_stamp(stamp + dt),
                    transform("odom", "base_link", (x, 1.0, 0.0), yaw90),
                ),
            ]
            self.bus.publish(
                self.key(self.config.topics.tf), self.codec.encode(tf_message(self.codec, items))
            )

    def publish_frame(self, stamp: float = STAMP, depth_m: float = 2.0) -> tuple[bytes, bytes]:
        """Publish an RGB and an aligned 16UC1 depth image with the same stamp."""
        pixels = np.zeros((HEIGHT, WIDTH, 3), dtype=np.uint8)
        pixels[:, :, 0] = np.arange(WIDTH, dtype=np.uint8)[None, :]
        color = self.codec.encode(rgb_image(self.codec, pixels, seconds_to_stamp(stamp), OPTICAL))
        depth = self.codec.encode(
            depth_image(
                self.codec,
                np.full((HEIGHT, WIDTH), depth_m),
                seconds_to_stamp(stamp),
                OPTICAL,
                "16UC1",
            )
        )
        self.bus.publish(self.key(self.config.topics.color_image), color)
        self.bus.publish(self.key(self.config.topics.depth_image), depth)
        return color, depth


class FakeVlm:
    """The vlm proxy's locate queryable."""

    def __init__(self, bus: Bus) -> None:
        self.codec = RosCodec()
        self.result = LocateResult(
            found=True,
            target="mailbox",
            detections=[SMALL_BOX, LARGE_BOX],
            selected=1,
            reply="You can send the letter by placing it in the mailbox.",
            model="fake-vl",
            server_time_s=0.1,
        )
        self.error: ErrorInfo | None = None
        self.silent = False
        self.hold: threading.Event | None = None
        self.calls: list[tuple[bytes, LocateQuery]] = []
        self.called = threading.Event()
        self.answered = threading.Event()
        self._handle = bus.serve(keys.vlm_locate(), self._on_locate)

    def _on_locate(self, query: Query) -> None:
        image = self.codec.decode(query.payload, IMAGE)
        assert image.encoding == "rgb8"
        assert query.attachment is not None
        self.calls.append((query.payload, decode(LocateQuery, query.attachment)))
        self.called.set()
        try:
            if self.hold is not None:
                assert self.hold.wait(WAIT_S)
            if self.silent:
                return
            if self.error is not None:
                reply_error(query, self.error.code, self.error.message)
            else:
                reply_model(query, self.result)
        finally:
            self.answered.set()

    def close(self) -> None:
        self._handle.close()


class FakeGrounding:
    """The grounding service's goal queryable: back-projects the box centre (no standoff)."""

    def __init__(self, bus: Bus) -> None:
        self.codec = RosCodec()
        self.error: ErrorInfo | None = None
        self.reached = False
        self.calls: list[tuple[bytes, GoalQuery]] = []
        self._handle = bus.serve(keys.grounding_goal(), self._on_goal)

    def _on_goal(self, query: Query) -> None:
        assert query.attachment is not None
        goal_query = decode(GoalQuery, query.attachment)
        self.calls.append((query.payload, goal_query))
        if self.error is not None:
            reply_error(query, self.error.code, self.error.message)
            return
        depth = image_to_array(self.codec.decode(query.payload, IMAGE))
        u, v = goal_query.bbox.center
        x0, y0 = goal_query.depth_offset or (0, 0)  # the payload: the box's region of the image
        d = float(depth[int(v) - y0, int(u) - x0])
        k = goal_query.intrinsics
        camera = ((u - k.cx) * d / k.fx, (v - k.cy) * d / k.fy, d)
        x, y, z = RigidTransform.from_message(goal_query.camera_to_map).apply(camera)
        reply_model(
            query,
            GoalEstimate(
                target=Point3(x=x, y=y, z=z),
                goal=NavGoal(position=Point3(x=x, y=y)),
                depth_m=d,
                pixel=(u, v),
                standoff_m=0.0,
                method=goal_query.method or GroundingMethod.ROBUST,
                reached=self.reached,
            ),
        )

    def close(self) -> None:
        self._handle.close()


class FakeNavigator:
    """The navigator's navigate and cancel queryables and its progress/result publications."""

    def __init__(self, bus: Bus, robot: str = ROBOT) -> None:
        self.bus = bus
        self.robot = robot
        self.accept = True
        self.refusal = ErrorInfo(
            code=ErrorCode.NAVIGATION_REJECTED, message="Nav2 rejected the goal"
        )
        """What the navigator answers when it does not ``accept``."""
        self.silent = False
        self.confirm_cancel = True
        self.commands: list[NavigateCommand] = []
        self.cancels: list[str] = []
        self.goal_ids: dict[str, str] = {}
        self._cond = threading.Condition()
        self._handles = [
            bus.declare_token(keys.alive("navigator", "fake")),
            bus.serve(keys.navigate(robot), self._on_navigate),
            bus.serve(keys.nav_cancel(robot, keys.ANY), self._on_cancel),
        ]

    def _on_navigate(self, query: Query) -> None:
        command = decode(NavigateCommand, query.payload)
        with self._cond:
            self.commands.append(command)
            self._cond.notify_all()
        if self.silent:
            return
        if self.accept:
            goal_id = command.adopt_goal_id or goal_id_text(new_goal_id())
            self.goal_ids[command.request_id] = goal_id
            answer = NavigateAccepted(request_id=command.request_id, accepted=True, goal_id=goal_id)
        else:
            answer = NavigateAccepted(
                request_id=command.request_id, accepted=False, error=self.refusal
            )
        reply_model(query, answer)

    def _on_cancel(self, query: Query) -> None:
        request_id = query.key.split("/")[-2]
        with self._cond:
            self.cancels.append(request_id)
            self._cond.notify_all()
        reply_model(query, CancelReply(request_id=request_id, accepted=True, message="canceling"))
        if self.confirm_cancel:
            self.finish(request_id, NavOutcome.CANCELED, "Nav2 canceled the goal")

    def wait_command(self, index: int = 0) -> NavigateCommand:
        with self._cond:
            assert self._cond.wait_for(lambda: len(self.commands) > index, timeout=WAIT_S)
            return self.commands[index]

    def wait_cancel(self, request_id: str) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: request_id in self.cancels, timeout=WAIT_S)

    def progress(self, request_id: str, distance: float) -> None:
        publish_model(
            self.bus,
            keys.nav_progress(self.robot, request_id),
            NavProgress(
                request_id=request_id,
                current_pose=Pose2D(x=3.0, y=3.1 - distance),
                distance_remaining=distance,
                navigation_time_s=1.0,
                estimated_time_remaining_s=distance / 0.26,
                number_of_recoveries=0,
            ),
        )

    def finish(
        self, request_id: str, outcome: NavOutcome, error_msg: str = "", code: int = 0
    ) -> None:
        publish_model(
            self.bus,
            keys.nav_result(self.robot, request_id),
            NavResult(request_id=request_id, outcome=outcome, error_code=code, error_msg=error_msg),
        )

    def close(self) -> None:
        for handle in self._handles:
            handle.close()


class Events:
    """Every RequestEvent published for a robot, per request."""

    def __init__(self, bus: Bus, robot: str = ROBOT) -> None:
        self._by_id: dict[str, list[RequestEvent]] = {}
        self._cond = threading.Condition()
        self._handle = bus.subscribe(keys.request_events(robot, keys.ANY), self._on_event)

    def _on_event(self, sample: Sample) -> None:
        event = decode(RequestEvent, sample.payload)
        assert sample.key == keys.request_events(event.robot, event.request_id)
        with self._cond:
            self._by_id.setdefault(event.request_id, []).append(event)
            self._cond.notify_all()

    def of(self, request_id: str) -> list[RequestEvent]:
        with self._cond:
            return list(self._by_id.get(request_id, []))

    def wait(
        self, request_id: str, predicate: Callable[[RequestEvent], bool], what: str
    ) -> list[RequestEvent]:
        """Wait until one of the request's events satisfies ``predicate``; return them all."""
        with self._cond:
            assert self._cond.wait_for(
                lambda: any(predicate(e) for e in self._by_id.get(request_id, [])),
                timeout=WAIT_S,
            ), f"{request_id} never had {what}: {self._by_id.get(request_id)}"
            return list(self._by_id[request_id])

    def wait_stage(self, request_id: str, stage: RequestStage) -> list[RequestEvent]:
        return self.wait(request_id, lambda e: e.stage is stage, f"stage {stage}")

    def wait_terminal(self, request_id: str) -> list[RequestEvent]:
        return self.wait(request_id, lambda e: e.stage.terminal, "a terminal event")

    def close(self) -> None:
        self._handle.close()


class World:
    """The coordinator with a robot and the other services around it."""

    def __init__(self, bus: Bus, journal_path: Path) -> None:
        self.bus = bus
        self.journal_path = journal_path
        self.config = RobotConfig(name=ROBOT)
        self.robot = FakeRobot(bus, self.config)
        self.vlm = FakeVlm(bus)
        self.grounding = FakeGrounding(bus)
        self.navigator = FakeNavigator(bus)
        self.events = Events(bus)
        self.service: CoordinatorService | None = None

    @staticmethod
    def assert_well_formed(events: list[RequestEvent]) -> None:
        """Seq counts from 0 without gaps, the first is accepted, exactly one terminal, last."""
        assert [e.seq for e in events] == list(range(len(events)))
        assert events[0].stage is RequestStage.ACCEPTED
        assert [e.stage.terminal for e in events].count(True) == 1
        assert events[-1].stage.terminal

    def settings(self, **overrides: object) -> CoordinatorSettings:
        values: dict[str, Any] = {
            "robots": [self.config],
            "vlm_timeout_s": WAIT_S,
            "grounding_timeout_s": WAIT_S,
            "navigate_timeout_s": WAIT_S,
            "navigation_timeout_s": 10.0,
            "nav_cancel_timeout_s": WAIT_S,
            "cancel_wait_s": WAIT_S,
            "frame_wait_s": 0.2,
            "first_frame_wait_s": 0.2,
            "progress_interval_s": 0.0,
            "startup_query_timeout_s": 1.0,
            "instance": "test",
            "journal_path": self.journal_path,
        }
        return CoordinatorSettings(**(values | overrides))

    def start(self, **overrides: object) -> CoordinatorService:
        self.service = CoordinatorService(self.bus, self.settings(**overrides))
        self.service.start()
        return self.service

    def ready(self) -> tuple[bytes, bytes]:
        """Publish TF and a fresh RGB-D frame."""
        self.robot.publish_tf()
        return self.robot.publish_frame()

    def wait_frames_seen(self, timeout: float) -> None:
        """Publish frames until the coordinator's robot status says it sees them."""

        def seen() -> bool:
            self.ready()
            status = query_model(
                self.bus, keys.robot_status(ROBOT), RobotStatus, timeout=5.0, service="coordinator"
            )
            return status.frames_ok

        wait_until(seen, timeout=timeout, what="the coordinator to see camera frames")

    def submit(
        self,
        text: str = "I need to send a letter",
        request_id: str | None = "r1",
        *,
        navigate: bool = True,
        answer_to: str | None = None,
        option: int | None = None,
    ) -> SubmitReply:
        message = SubmitRequest(
            text=text, request_id=request_id, navigate=navigate, answer_to=answer_to, option=option
        )
        return query_model(
            self.bus,
            keys.requests(ROBOT),
            SubmitReply,
            encode(message),
            timeout=WAIT_S,
            service="coordinator",
        )

    def cancel(self, request_id: str) -> CancelReply:
        return query_model(
            self.bus,
            keys.request_cancel(ROBOT, request_id),
            CancelReply,
            timeout=WAIT_S,
            service="coordinator",
        )

    def close(self) -> None:
        if self.service is not None:
            self.service.close()
        for part in (self.events, self.navigator, self.grounding, self.vlm, self.robot):
            part.close()


@pytest.fixture
def world(tmp_path: Path) -> Iterator[World]:
    bus = InMemoryBus()
    w = World(bus, tmp_path / "journal.sqlite3")
    yield w
    w.close()
    bus.close()


WorldFactory = Callable[[Bus], World]


@pytest.fixture
def make_world(tmp_path: Path) -> Iterator[WorldFactory]:
    """Return a factory of worlds on a given bus (a Zenoh one, say), closed after the test."""
    worlds: list[World] = []

    def make(bus: Bus) -> World:
        made = World(bus, tmp_path / f"journal-{len(worlds)}.sqlite3")
        worlds.append(made)
        return made

    yield make
    for made in worlds:
        made.close()
