"""Every Zenoh key expression langnav uses, built in one place.

langnav's own keys, all under ``langnav/v1/`` (the public API for other apps)::

    robots/<robot>/requests                queryable  SubmitRequest -> SubmitReply
    robots/<robot>/requests/<id>           queryable  (no payload) -> RequestRecord
    robots/<robot>/requests/<id>/events    publisher  RequestEvent
    robots/<robot>/requests/<id>/cancel    queryable  (no payload) -> CancelReply
    robots/<robot>/status                  queryable  (no payload) -> RobotStatus
    robots/<robot>/history                 queryable  HistoryQuery (or none) -> RequestPage
    vlm/locate                             queryable  Image CDR + LocateQuery -> LocateResult
    vlm/describe                           queryable  Image CDR + DescribeQuery -> SceneDescription
    vlm/choose                             queryable  ChooseQuery -> ChooseResult
    vlm/cancel/<id>                        publisher  (no payload): abandon request <id>'s VLM calls
    grounding/goal                         queryable  Image CDR + GoalQuery -> GoalEstimate
    robots/<robot>/navigate                queryable  NavigateCommand -> NavigateAccepted
    robots/<robot>/navigate/<id>/progress  publisher  NavProgress
    robots/<robot>/navigate/<id>/result    publisher  NavResult
    robots/<robot>/navigate/<id>/cancel    queryable  (no payload) -> CancelReply
    robots/<robot>/spin                    queryable  SpinCommand -> NavigateAccepted
    robots/<robot>/spin/<id>/progress      publisher  SpinProgress
    robots/<robot>/spin/<id>/result        publisher  NavResult
    robots/<robot>/spin/<id>/cancel        queryable  (no payload) -> CancelReply
    memory                                 queryable  (robot=<robot>) -> MemorySnapshot
    alive/<service>/<instance>             liveliness token
    sim/robots/<robot>/pose                queryable  SimSetPose -> Pose2D (simulator only)
    sim/robots/<robot>/hide                queryable  SimHideObjects -> SimHideObjects (simulator)
    sim/robots/<robot>/state               publisher  SimRobotState (simulator only)

Robot-side keys follow zenoh-bridge-ros2dds: the ROS name without its leading ``/``, prefixed
by the robot's namespace (``bot1/camera/color/image_raw``); :func:`robot_keys` names one robot's.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shared.settings import RobotConfig

ROOT = "langnav/v1"
ANY = "*"

_CHUNK = re.compile(r"[A-Za-z0-9_.-]+")


def chunk(value: str) -> str:
    """Check that ``value`` is one plain key chunk (no ``/``, wildcards or ``$``)."""
    # fullmatch: "$" would let a final newline through, into logs and records.
    if value != ANY and not _CHUNK.fullmatch(value):
        raise ValueError(f"not a valid key chunk: {value!r}")
    return value


def robot_root(robot: str) -> str:
    """Return the root of one robot's langnav keys."""
    return f"{ROOT}/robots/{chunk(robot)}"


def requests(robot: str) -> str:
    """Return the submit queryable of a robot."""
    return f"{robot_root(robot)}/requests"


def request(robot: str, request_id: str) -> str:
    """Return the record queryable of one request."""
    return f"{requests(robot)}/{chunk(request_id)}"


def request_events(robot: str, request_id: str = ANY) -> str:
    """Return the event publication key of one request (or of all with ``*``)."""
    return f"{request(robot, request_id)}/events"


def event_request_id(key: str) -> str:
    """Return the ``<id>`` of a ``robots/<robot>/requests/<id>/events`` key (ValueError if none)."""
    parts = key.split("/")
    root = ROOT.split("/")
    if (
        len(parts) != len(root) + 5
        or parts[: len(root) + 1] != root + ["robots"]
        or parts[-3] != "requests"
        or parts[-1] != "events"
    ):
        raise ValueError(f"not a request event key: {key!r}")
    return chunk(parts[-2])


def request_cancel(robot: str, request_id: str) -> str:
    """Return the cancel queryable of one request."""
    return f"{request(robot, request_id)}/cancel"


def robot_status(robot: str = ANY) -> str:
    """Return the status queryable of a robot (``*`` to list all robots)."""
    return f"{robot_root(robot)}/status"


def request_history(robot: str) -> str:
    """Return the queryable of a robot's request history (the journal, newest first)."""
    return f"{robot_root(robot)}/history"


def robot_of(key: str) -> str:
    """Return the robot chunk of any key under ``langnav/v1/robots/<robot>/``."""
    prefix = f"{ROOT}/robots/"
    if not key.startswith(prefix):
        raise ValueError(f"not a robot key: {key!r}")
    return key[len(prefix) :].split("/", 1)[0]


def vlm_locate() -> str:
    """Return the VLM proxy's locate queryable."""
    return f"{ROOT}/vlm/locate"


def vlm_describe() -> str:
    """Return the VLM proxy's describe queryable (what a frame shows)."""
    return f"{ROOT}/vlm/describe"


def vlm_choose() -> str:
    """Return the VLM proxy's choose queryable (which listed option a request means)."""
    return f"{ROOT}/vlm/choose"


def vlm_cancel(request_id: str = ANY) -> str:
    """Return where the coordinator says a request's VLM calls are no longer wanted."""
    return f"{ROOT}/vlm/cancel/{chunk(request_id)}"


def grounding_goal() -> str:
    """Return the grounding service's goal queryable."""
    return f"{ROOT}/grounding/goal"


def navigate(robot: str) -> str:
    """Return the navigator's command queryable for a robot."""
    return f"{robot_root(robot)}/navigate"


def nav_progress(robot: str, request_id: str) -> str:
    """Return the progress publication of one navigation."""
    return f"{navigate(robot)}/{chunk(request_id)}/progress"


def nav_result(robot: str, request_id: str) -> str:
    """Return the result publication of one navigation."""
    return f"{navigate(robot)}/{chunk(request_id)}/result"


def nav_request_id(key: str) -> str:
    """Return the ``<id>`` of a ``robots/<robot>/navigate/<id>/…`` key (ValueError if none)."""
    parts = key.split("/")
    if len(parts) != 7 or parts[:3] != ROOT.split("/") + ["robots"] or parts[4] != "navigate":
        raise ValueError(f"not a navigation key: {key!r}")
    return chunk(parts[5])


def nav_cancel(robot: str, request_id: str) -> str:
    """Return the cancel queryable of one navigation."""
    return f"{navigate(robot)}/{chunk(request_id)}/cancel"


def spin(robot: str) -> str:
    """Return the navigator's turn-in-place command queryable for a robot (Nav2's Spin)."""
    return f"{robot_root(robot)}/spin"


def spin_progress(robot: str, request_id: str) -> str:
    """Return the progress publication of one spin."""
    return f"{spin(robot)}/{chunk(request_id)}/progress"


def spin_result(robot: str, request_id: str) -> str:
    """Return the result publication of one spin."""
    return f"{spin(robot)}/{chunk(request_id)}/result"


def spin_cancel(robot: str, request_id: str) -> str:
    """Return the cancel queryable of one spin."""
    return f"{spin(robot)}/{chunk(request_id)}/cancel"


def memory() -> str:
    """Return the coordinator's object memory queryable (parameter ``robot=<robot>``)."""
    return f"{ROOT}/memory"


def alive(service: str, instance: str = ANY) -> str:
    """Return the liveliness token key of a service instance."""
    return f"{ROOT}/alive/{chunk(service)}/{chunk(instance)}"


def alive_prefixed(service: str, prefix: str) -> str:
    """Return a key matching the tokens of the service instances named ``<prefix>...``."""
    return f"{ROOT}/alive/{chunk(service)}/{chunk(prefix)}$*"


def sim_pose(robot: str) -> str:
    """Return the simulator's queryable that places a simulated robot (tests, evaluation)."""
    return f"{ROOT}/sim/robots/{chunk(robot)}/pose"


def sim_hide(robot: str) -> str:
    """Return the simulator's queryable that takes objects out of (or back into) one simulated
    robot's camera view, as if moved away (tests)."""
    return f"{ROOT}/sim/robots/{chunk(robot)}/hide"


def sim_robot_state(robot: str = ANY) -> str:
    """Return where a simulator publishes one robot's pose (``*``: every simulated robot)."""
    return f"{ROOT}/sim/robots/{chunk(robot)}/state"


# ---------------------------------------------------------------- robot side (bridge)


def ros_key(namespace: str, ros_name: str) -> str:
    """Map a ROS name to its bridge key: drop the leading ``/``, prefix the namespace."""
    name = ros_name.strip("/")
    if not name:
        raise ValueError("empty ROS name")
    ns = namespace.strip("/")
    return f"{ns}/{name}" if ns else name


@dataclass(frozen=True)
class ActionKeys:
    """The five keys the bridge exposes for one ROS 2 action."""

    send_goal: str
    cancel_goal: str
    get_result: str
    feedback: str
    status: str


def action_keys(namespace: str, action_name: str) -> ActionKeys:
    """Return the bridge keys of an action server (``/navigate_to_pose``)."""
    base = f"{ros_key(namespace, action_name)}/_action"
    return ActionKeys(
        send_goal=f"{base}/send_goal",
        cancel_goal=f"{base}/cancel_goal",
        get_result=f"{base}/get_result",
        feedback=f"{base}/feedback",
        status=f"{base}/status",
    )


@dataclass(frozen=True)
class RobotKeys:
    """The bridge keys of one robot, grouped by how langnav uses them."""

    images: tuple[str, ...]
    """Colour (raw, and the JPEG one when the robot is read compressed) and depth."""
    color: str
    """The colour topic langnav reads (one of ``images``)."""
    camera_info: str
    tf: str
    tf_static: str
    map: str
    plan: str
    action: ActionKeys
    spin: ActionKeys
    """Nav2's Spin behaviour."""

    @property
    def published(self) -> tuple[str, ...]:
        """Every key the robot side publishes."""
        a, s = self.action, self.spin
        return (
            *self.images,
            self.camera_info,
            self.tf,
            self.tf_static,
            self.map,
            self.plan,
            a.feedback,
            a.status,
            s.feedback,
            s.status,
        )

    @property
    def latched(self) -> tuple[str, ...]:
        """The transient-local topics, also served to late joiners."""
        return (self.camera_info, self.tf_static, self.map, self.action.status, self.spin.status)


def robot_keys(robot: RobotConfig) -> RobotKeys:
    """Return the bridge keys of ``robot``."""
    ns, topics = robot.bridge_namespace, robot.topics
    colors = dict.fromkeys([topics.color_image, robot.color_topic])
    return RobotKeys(
        images=tuple(ros_key(ns, t) for t in (*colors, topics.depth_image)),
        color=ros_key(ns, robot.color_topic),
        camera_info=ros_key(ns, topics.camera_info),
        tf=ros_key(ns, topics.tf),
        tf_static=ros_key(ns, topics.tf_static),
        map=ros_key(ns, topics.map),
        plan=ros_key(ns, topics.plan),
        action=action_keys(ns, topics.navigate_to_pose),
        spin=action_keys(ns, topics.spin),
    )
