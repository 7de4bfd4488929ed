"""How the processes of one local system are wired together: ports, identities, environment.

:class:`StackConfig` says what the system is (ports, robots, routers, restart policy);
:func:`environment` and :func:`identity_environment` turn it into the environment each process
gets, the same variables compose sets, so this is also a readable map of how the services are
wired together. :func:`write_access` writes a run's credentials and its routers' access control
(``tooling.access``); :func:`session_settings` is how a process of ours joins such a router.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from shared.settings import RobotConfig, ZenohSettings
from tooling import access

log = logging.getLogger("langnav.stack")

SERVICES = ("sim_robot", "vlm", "grounding", "navigator", "coordinator", "gateway")
"""Start order: the robot side first, the public face last."""

IDENTITIES = {
    "sim_robot": access.SIMULATOR,
    "vlm": access.VLM,
    "grounding": access.GROUNDING,
    "navigator": access.NAVIGATOR,
    "coordinator": access.COORDINATOR,
    "gateway": access.GATEWAY,
}
"""The Zenoh identity each process authenticates as (``tooling.access``)."""


@dataclass(frozen=True)
class RestartPolicy:
    """How a stack brings back a process that exited: bounded retries with backoff."""

    max_restarts: int = 5
    """Restarts of one process allowed within ``window_s``; the next exit gives up."""
    window_s: float = 120.0
    backoff_s: float = 1.0
    """Delay before a restart, doubled for each earlier exit of that process within the window."""
    max_backoff_s: float = 16.0


@dataclass(frozen=True)
class MeshedRouterConfig:
    """A second router of a stack, on loopback, meshed with its router (``access.MeshedRouter``:
    a robot's own, a GPU host's). The processes of ``identities`` connect to it instead."""

    name: str
    port: int
    identities: tuple[str, ...]
    command: Sequence[str]
    """How to run it (e.g. ``zenohd -c <access.meshed_file(secrets_dir, name)>``)."""

    @property
    def endpoint(self) -> str:
        """Its Zenoh endpoint."""
        return f"tcp/127.0.0.1:{self.port}"


@dataclass
class StackConfig:
    """Ports and options of one local system."""

    router_port: int = 7447
    gateway_port: int = 8000
    vlm_server_port: int = 8001
    robots: Sequence[str] = ("bot1",)
    color_compressed: bool = False
    """Colour from each robot's ``…/compressed`` topic (``RobotConfig.color_compressed``)."""
    log_dir: Path | None = None
    """Write each process's output to ``<log_dir>/<name>.log`` instead of this terminal, and
    keep the coordinator's journal there."""
    user_journal: bool = False
    """Keep the coordinator's journal where it keeps it by default (the user's state directory,
    across runs: ``make run``). False: one of this stack's own — beside its logs, or in its
    private folder — so stacks never restore each other's requests."""
    env: dict[str, str] = field(default_factory=dict)
    """Extra environment for every process (e.g. ``LANGNAV_SIM_WORLD``)."""
    router_command: Sequence[str] | None = None
    """Run this router instead of ``python -m tooling.router`` (e.g. ``zenohd -l <endpoint>``);
    it must listen on :attr:`router_endpoint`."""
    extra_processes: Mapping[str, Sequence[str]] = field(default_factory=dict)
    """More processes (name → command, e.g. a zenoh-bridge-ros2dds), started after the router
    and before the services with the same environment, stopped after them."""
    meshed: Sequence[MeshedRouterConfig] = ()
    """Routers meshed with the stack's (started after it as ``router-<name>``, stopped after
    the services); the identities they serve, extra processes included, connect to them."""
    restart: RestartPolicy | None = field(default_factory=RestartPolicy)
    """How exited processes are restarted once the stack is up; None: never (each exit is
    still reaped and logged)."""
    secrets_dir: Path | None = None
    """Where the run's Zenoh credentials and router configuration go (``access.ROUTER_CONFIG``,
    one ``<identity>.password`` each; passwords already there are kept). None: a private
    temporary folder, removed at stop."""

    def robot_configs(self) -> list[RobotConfig]:
        """Return the robots of this stack as the services are told them."""
        return [RobotConfig(name=r, color_compressed=self.color_compressed) for r in self.robots]

    @property
    def router_endpoint(self) -> str:
        """The router's Zenoh endpoint."""
        return f"tcp/127.0.0.1:{self.router_port}"

    @property
    def gateway_url(self) -> str:
        """The gateway's base URL."""
        return f"http://127.0.0.1:{self.gateway_port}"


def environment(config: StackConfig, secrets_dir: Path | None) -> dict[str, str]:
    """Return the environment every process of a stack gets (identities aside), its
    credentials in ``secrets_dir`` once written."""
    c = config
    robots = json.dumps([{"name": r, "color_compressed": c.color_compressed} for r in c.robots])
    env = dict(os.environ)
    # Never inherit an identity: each process gets its own (identity_environment).
    for name in ("LANGNAV_ZENOH_USER", "LANGNAV_ZENOH_PASSWORD_FILE"):
        env.pop(name, None)
    if secrets_dir is not None:
        env["LANGNAV_ROUTER_CONFIG"] = str(secrets_dir / access.ROUTER_CONFIG)
    env.update(
        {
            "LANGNAV_ZENOH_CONNECT": json.dumps([c.router_endpoint]),
            "LANGNAV_ROUTER_LISTEN": json.dumps([c.router_endpoint]),
            "LANGNAV_SIM_ROBOTS": robots,
            "LANGNAV_SIM_VLM_PORT": str(c.vlm_server_port),
            "LANGNAV_VLM_BASE_URL": f"http://127.0.0.1:{c.vlm_server_port}/v1",
            "LANGNAV_NAVIGATOR_ROBOTS": robots,
            "LANGNAV_COORDINATOR_ROBOTS": robots,
            "LANGNAV_GROUNDING_ROBOTS": robots,
            "LANGNAV_GATEWAY_ROBOTS": robots,
            "LANGNAV_GATEWAY_PORT": str(c.gateway_port),
            "PYTHONUNBUFFERED": "1",
            "MALLOC_ARENA_MAX": "2",  # as in the containers (deploy/Dockerfile)
        }
    )
    if not c.user_journal:
        # One journal per stack, kept across its processes' restarts, never the user's.
        folder = c.log_dir if c.log_dir is not None else secrets_dir
        if folder is not None:
            env["LANGNAV_COORDINATOR_JOURNAL_PATH"] = str(folder / "coordinator-journal.sqlite3")
    env.update(c.env)
    env.update(simulated_world_environment(env, c.robots))
    return env


def identity_environment(
    config: StackConfig, secrets_dir: Path | None, name: str
) -> dict[str, str]:
    """Return the Zenoh credentials process ``name`` gets (none for the routers and extras),
    and the meshed router it connects to if one serves its identity."""
    identity = IDENTITIES.get(name)
    if identity is None or secrets_dir is None:
        return {}
    env = {
        "LANGNAV_ZENOH_USER": identity,
        "LANGNAV_ZENOH_PASSWORD_FILE": str(access.password_file(secrets_dir, identity)),
    }
    for router in config.meshed:
        if identity in router.identities:
            env["LANGNAV_ZENOH_CONNECT"] = json.dumps([router.endpoint])
    return env


def session_settings(config: StackConfig, secrets_dir: Path, identity: str) -> ZenohSettings:
    """Return how a process of ours joins a stack's router as ``identity``."""
    return ZenohSettings(
        connect=[config.router_endpoint],
        mode="client",
        listen=[],
        user=identity,
        password_file=access.password_file(secrets_dir, identity),
    )


def write_access(config: StackConfig) -> tuple[Path, bool]:
    """Write a run's credentials and the routers' access control (every process's); return
    the folder and whether it is the run's own (a temporary one, to remove at the end)."""
    folder = config.secrets_dir
    own = folder is None
    if folder is None:
        folder = Path(tempfile.mkdtemp(prefix="langnav-zenoh-"))
    access.write_deployment(
        folder,
        config.robot_configs(),
        simulator=True,
        listen=[config.router_endpoint],
        meshed=[
            access.MeshedRouter(
                name=m.name,
                identities=m.identities,
                listen=(m.endpoint,),
                connect=(config.router_endpoint,),
            )
            for m in config.meshed
        ],
    )
    return folder, own


EXAMPLE_REQUESTS = 3
"""How many of the world's case prompts the chat page's welcome text suggests."""


def simulated_world_environment(env: Mapping[str, str], robots: Sequence[str]) -> dict[str, str]:
    """Return what the simulated world adds to ``env`` (what ``env`` sets already stays):
    the chat page's example requests (the world's case prompts) and, for several robots,
    start poses in a row beside the world's start. A world that does not load adds nothing:
    the simulator says what is wrong with it."""
    from sim_robot.config import SimSettings
    from sim_robot.core.starts import spread_starts
    from sim_robot.core.world import WorldError, load_world

    try:
        world = load_world(env.get("LANGNAV_SIM_WORLD", SimSettings.model_fields["world"].default))
    except WorldError:
        return {}
    added = {}
    prompts = list(dict.fromkeys(case.prompt for case in world.cases))[:EXAMPLE_REQUESTS]
    if prompts and "LANGNAV_GATEWAY_EXAMPLE_REQUESTS" not in env:
        added["LANGNAV_GATEWAY_EXAMPLE_REQUESTS"] = json.dumps(prompts)
    if len(robots) > 1 and "LANGNAV_SIM_START_POSES" not in env:
        try:
            starts = spread_starts(world, robots)
        except ValueError as exc:
            log.warning("%s", exc)
        else:
            poses = {name: pose.model_dump() for name, pose in starts.items()}
            added["LANGNAV_SIM_START_POSES"] = json.dumps(poses)
    return added
