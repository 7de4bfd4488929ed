"""The whole simulator process: one RobotNode per robot and the simulated VLM server."""

from __future__ import annotations

import logging
import math
import re
import threading

from shared import keys
from shared.bus import Bus, Closeable
from shared.messages import Pose2D
from shared.settings import RobotConfig
from sim_robot.adapters.dds import RosNode
from sim_robot.adapters.http_server import UvicornThread
from sim_robot.adapters.robot_node import RobotNode, RobotNodeConfig
from sim_robot.adapters.ros_link import RosLink, ZenohRosLink
from sim_robot.adapters.roster import Roster
from sim_robot.config import SimSettings
from sim_robot.core.clock import SimClock
from sim_robot.core.embedder import get_embedder
from sim_robot.core.mapping import build_map
from sim_robot.core.world import Pose, World
from sim_robot.vlm_server import TargetChooser, VlmServerSettings, create_app

log = logging.getLogger(__name__)


def _noise_seed(world: World, index: int) -> int | None:
    """Give each robot of a process its own depth noise (None: the camera has no noise)."""
    noise = world.camera.noise
    return None if noise is None else noise.seed + index


def vlm_settings_for(world: World, settings: VlmServerSettings) -> VlmServerSettings:
    """Add the world's descriptions (objects and robot body) the VLM settings lack."""
    extra = {o.label: o.description for o in world.objects if o.description}
    if world.robot.description:
        extra.setdefault(world.robot.label, world.robot.description)
    return settings.model_copy(update={"descriptions": {**extra, **settings.descriptions}})


def ros_node_name(robot: RobotConfig) -> str:
    """Return the ROS node name of a simulated robot in ``dds`` mode (``langnav_sim_<name>``)."""
    return "langnav_sim_" + re.sub(r"[^A-Za-z0-9_]", "_", robot.name)


def ros_link_for(bus: Bus, settings: SimSettings, index: int) -> RosLink:
    """Return the ROS side of the ``index``-th robot: the bridge's keys, or a node on DDS."""
    robot = settings.robots[index]
    if settings.ros_transport == "zenoh":
        return ZenohRosLink(bus, robot.bridge_namespace)
    # Not namespaced: the robot's bridge adds its namespace to every name, as on a real robot.
    return RosNode(settings.dds_domain + index, ros_node_name(robot), distro=robot.ros_distro)


def _check_apart(starts: dict[str, Pose], radius: float) -> None:
    """Refuse start poses that put two robots of this process on top of each other."""
    names = sorted(starts)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            pa, pb = starts[a], starts[b]
            if math.hypot(pa.x - pb.x, pa.y - pb.y) < 2.0 * radius:
                raise ValueError(
                    f"robots {a} and {b} would start overlapping at ({pa.x:.2f}, {pa.y:.2f}) "
                    f"and ({pb.x:.2f}, {pb.y:.2f}); give them start_poses at least "
                    f"{2.0 * radius:.2f} m apart"
                )


class Simulator:
    """Start and stop every simulated robot and the VLM server of one process.

    The robots share one simulated clock and one occupancy grid of the world.
    """

    def __init__(
        self, bus: Bus, world: World, settings: SimSettings, *, clock: SimClock | None = None
    ) -> None:
        self.settings = settings
        self.clock = clock or SimClock(settings.speed, settings.epoch)
        self._bus = bus
        self._world = world
        starts = {
            r.name: settings.start_poses.get(r.name, world.robot.start) for r in settings.robots
        }
        _check_apart(starts, settings.nav.robot_radius)
        self.grid = build_map(
            world,
            settings.map,
            reach=settings.nav.inflation_radius + settings.map.resolution,
            include=[(p.x, p.y) for p in starts.values()],
        )
        self.nodes: list[RobotNode] = []
        self._roster = Roster()
        self._listening: Closeable | None = None
        try:
            self._make_nodes(bus, world, settings, starts)
        except BaseException:
            for made in self.nodes:  # each holds its ROS side (a DDS participant, queryables)
                made.close()
            raise
        histories = [node.history for node in self.nodes]
        self.http: UvicornThread | None = None
        self._chooser: TargetChooser | None = None
        if settings.vlm_enabled:
            vlm_settings = vlm_settings_for(world, settings.vlm)
            self._chooser = TargetChooser(get_embedder, vlm_settings)
            app = create_app(lambda: histories, vlm_settings, self._chooser)
            self.http = UvicornThread(
                app, settings.vlm_host, settings.vlm_port, log_level=settings.log_level
            )
        self._tokens: list[Closeable] = []

    def _make_nodes(
        self, bus: Bus, world: World, settings: SimSettings, starts: dict[str, Pose]
    ) -> None:
        """Make every robot's node (``self.nodes``), each at its start pose."""
        for index, robot in enumerate(settings.robots):
            start = starts[robot.name]
            pose = Pose2D(frame_id=robot.map_frame, x=start.x, y=start.y, yaw=start.yaw)
            link = ros_link_for(bus, settings, index)
            try:
                config = RobotNodeConfig(
                    robot=robot,
                    world=world,
                    start=pose,
                    grid=self.grid,
                    clock=self.clock,
                    nav=settings.nav,
                    frame_rate=settings.frame_rate,
                    tf_rate=settings.tf_rate,
                    depth_encoding=settings.depth_encoding,
                    result_timeout_s=settings.result_timeout_s,
                    noise_seed=_noise_seed(world, index),
                    # Cameras are not in step: spread the robots' frames over the period.
                    camera_phase=index / len(settings.robots),
                    background_nice=settings.background_nice,
                )
                node = RobotNode(bus, config, link=link, roster=self._roster)
            except BaseException:
                link.close()  # no node owns it yet
                raise
            self.nodes.append(node)
            problem = node.nav.place(pose)
            if problem is not None:
                raise ValueError(f"start pose of robot {robot.name}: {problem}")

    def start(self) -> None:
        """Bring up the VLM server first (it may fail on a busy port), then the robots."""
        if self.http is not None:
            self.http.start()
        if self._chooser is not None:
            # Load the language model and embed the world's labels now, not on the first
            # request (1-2 s), which the user would wait for.
            threading.Thread(
                target=self._chooser.warm_up,
                args=(sorted({o.label for o in self._world.objects}),),
                name="sim-vlm-warm-up",
                daemon=True,
            ).start()
        self._listening = self._roster.listen(self._bus)
        for node in self.nodes:
            node.start()
            self._tokens.append(self._bus.declare_token(keys.alive("sim_robot", node.robot.name)))
        log.info(
            "simulating world %s (map %d x %d cells at %g m) with robots %s at speed %g",
            self._world.name,
            self.grid.cols,
            self.grid.rows,
            self.grid.resolution,
            [node.robot.name for node in self.nodes],
            self.settings.speed,
        )

    def close(self) -> None:
        """Stop the robots (ending their goals) and the VLM server, each bounded."""
        for token in self._tokens:
            token.close()
        self._tokens = []
        for node in self.nodes:
            node.close()
        if self._listening is not None:
            self._listening.close()
            self._listening = None
        if self.http is not None:
            self.http.stop()
