"""Settings of the simulator process (``LANGNAV_SIM_…``; nested fields with ``__``)."""

from __future__ import annotations

from typing import Literal, Self

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from shared.settings import RobotConfig, ZenohSettings, default_robots
from sim_robot.core.goals import NavParams
from sim_robot.core.mapping import MapParams
from sim_robot.core.world import Pose
from sim_robot.vlm_server import VlmServerSettings


class SimSettings(BaseSettings):
    """Everything the simulator process needs; tests build it with keyword arguments."""

    model_config = SettingsConfigDict(
        env_prefix="LANGNAV_SIM_", env_nested_delimiter="__", extra="forbid", populate_by_name=True
    )

    world: str = "exp2_person_mailbox"
    """A shipped world's name or a path to a world YAML file."""
    robots: list[RobotConfig] = Field(default_factory=default_robots, min_length=1)
    start_poses: dict[str, Pose] = Field(default_factory=dict)
    """Start pose per robot name, overriding the world's ``robot.start``."""
    frame_rate: float = Field(default=5.0, gt=0.0, le=30.0)
    """RGB-D frames per second (wall clock)."""
    tf_rate: float = Field(default=20.0, gt=0.0, le=100.0)
    """Rate of /tf and of the motion simulation (wall clock)."""
    speed: float = Field(default=1.0, gt=0.0, le=20.0)
    """Simulated seconds per wall-clock second; every published stamp is simulated time."""
    epoch: float | None = Field(default=None, ge=0.0)
    """Simulated time at start-up (s since the Unix epoch); None: the wall-clock time then."""
    map: MapParams = Field(default_factory=MapParams)
    """How the world is rasterised into the occupancy grid (``LANGNAV_SIM_MAP__RESOLUTION`` …)."""
    nav: NavParams = Field(default_factory=NavParams)
    """Motion limits, costmap and behaviour of the Nav2-like server (``LANGNAV_SIM_NAV__…``)."""
    depth_encoding: Literal["16UC1", "32FC1"] = "16UC1"
    result_timeout_s: float = Field(default=3600.0, gt=0.0)
    """Longest a get_result query waits for its goal to end before answering with its status."""
    ros_transport: Literal["zenoh", "dds"] = "zenoh"
    """Where each robot's ROS side lives: ``zenoh`` puts it straight on the keys its bridge would
    use; ``dds`` makes each robot a ROS 2 node on DDS (CycloneDDS, as rmw_cyclonedds_cpp), for a
    zenoh-bridge-ros2dds per robot (``--namespace /<namespace> --domain <its domain>``) to carry
    to those same keys. Simulator-only keys (state, pose, liveliness, the VLM server) stay on
    Zenoh."""
    dds_domain: int = Field(default=0, ge=0, le=232)
    """DDS domain of the first robot in ``dds`` mode; the i-th robot of ``robots`` (from 0) is on
    ``dds_domain + i``, a DDS network of its own like a real robot's. ``CYCLONEDDS_URI``
    configures the rest (e.g. loopback-only discovery)."""
    vlm_enabled: bool = True
    """Serve the simulated VLM server (off when a real VLM server is used)."""
    vlm_host: str = "127.0.0.1"
    vlm_port: int = Field(default=8001, ge=0, le=65535)
    vlm: VlmServerSettings = Field(default_factory=VlmServerSettings)
    background_nice: int = Field(default=0, ge=0, le=19)
    """How much lower (nice) each robot's motion, camera and planner threads run than the rest
    of the process, whose action servers and bus answer langnav (see
    ``adapters/priority.py``). For a simulator sharing a host with langnav; the benchmarks set
    10."""
    log_level: str = "INFO"
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)

    @model_validator(mode="after")
    def _robots_consistent(self) -> Self:
        names = [r.name for r in self.robots]
        namespaces = [r.bridge_namespace for r in self.robots]
        if len(set(names)) != len(names) or len(set(namespaces)) != len(namespaces):
            raise ValueError("robot names and bridge namespaces must be unique")
        last_domain = self.dds_domain + len(self.robots) - 1
        if self.ros_transport == "dds" and last_domain > 232:
            raise ValueError(
                f"dds_domain {self.dds_domain} + {len(self.robots)} robots needs DDS domains up "
                f"to {last_domain}; the highest is 232"
            )
        unknown = sorted(set(self.start_poses) - set(names))
        if unknown:
            raise ValueError(f"start_poses names unknown robots {unknown}; robots are {names}")
        return self
