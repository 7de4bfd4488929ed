"""The bus is least-privilege: each forged path of issue 14 is refused, the allowed ones work.

Both routers run the configuration ``tooling.access`` generates (user/password authentication
and access control): the real zenohd 1.10 that compose runs (``make zenohd`` builds it; skipped
without it) and the Python router of ``make run`` (the same Rust engine inside eclipse-zenoh).
Every attempt is made by a session that authenticated as the identity named, against a real
subscriber or queryable of the identity that owns the key, so a refusal is the router's doing.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import pytest
import zenoh

from shared import keys
from shared.bus import Query, Sample, fetch_latched
from shared.health import host_instance_prefix, probe
from shared.settings import RobotConfig, ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session, zenoh_config
from tooling import access
from tooling.procs import free_port, port_open, service_process, wait_until

ROBOTS = [RobotConfig(name="bot1"), RobotConfig(name="bot2")]
BOT1 = keys.robot_keys(ROBOTS[0])
REFUSED_WAIT_S = 0.6
"""How long a refused put is waited for once an allowed one on the same key has arrived."""
QUERY_TIMEOUT_S = 1.5


@dataclass
class Deployment:
    """A router with access control, and one bus per identity (opened on first use)."""

    endpoint: str
    secrets: Path
    elsewhere: dict[str, str] = field(default_factory=dict)
    """Identities that log in to another router of a mesh: its endpoint."""
    buses: dict[str, ZenohBus] = field(default_factory=dict)
    sessions: list[zenoh.Session] = field(default_factory=list)

    def settings(self, identity: str) -> ZenohSettings:
        return ZenohSettings(
            connect=[self.elsewhere.get(identity, self.endpoint)],
            user=identity,
            password_file=access.password_file(self.secrets, identity),
        )

    def bus(self, identity: str) -> ZenohBus:
        if identity not in self.buses:
            session = open_session(self.settings(identity))
            self.sessions.append(session)
            self.buses[identity] = ZenohBus(session, workers=2)
        return self.buses[identity]

    def close(self) -> None:
        for bus in self.buses.values():
            bus.close()
        for session in self.sessions:
            session.close()  # type: ignore[no-untyped-call]  # zenoh's stub lacks the type


def _router(
    command: str | list[str], port: int, env: dict[str, str]
) -> AbstractContextManager[subprocess.Popen[bytes]]:
    """Run a router (a Python module, or zenohd's command line) in exactly ``env``."""
    return service_process(
        command,
        env=env,
        inherit=False,
        ready=partial(port_open, port),
        what=f"the router ({command if isinstance(command, str) else command[0]})",
        timeout=15,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


@pytest.fixture(scope="module", params=["zenohd", "python"])
def deployment(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Deployment]:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    secrets = tmp_path_factory.mktemp("zenoh-secrets")
    config = access.write_deployment(secrets, ROBOTS, simulator=True, listen=[endpoint])
    env = {k: v for k, v in os.environ.items() if not k.startswith("LANGNAV_")}
    if request.param == "zenohd":
        zenohd = request.getfixturevalue("zenohd_binary")
        router = _router([zenohd, "-c", str(config)], port, env)
    else:
        env |= {"LANGNAV_ROUTER_CONFIG": str(config), "LANGNAV_ROUTER_LISTEN": f'["{endpoint}"]'}
        router = _router("tooling.router", port, env)
    with router:
        deployed = Deployment(endpoint, secrets)
        try:
            yield deployed
        finally:
            deployed.close()


# ---------------------------------------------------------------- helpers


def _settle() -> None:
    # Declarations travel through the router before they take effect.
    time.sleep(0.3)


def delivered(
    d: Deployment, *, sender: str, receiver: str, key: str, owner: str, sub_key: str | None = None
) -> bool:
    """Whether ``sender``'s put on ``key`` reaches ``receiver``'s subscriber on ``sub_key``.

    ``owner``, who may put on ``key``, puts first: once that arrives the path is proven up, and
    ``sender``'s put gets :data:`REFUSED_WAIT_S` more to arrive.
    """
    assert sender != receiver, "a session hears its own puts without the router"
    got: list[bytes] = []
    arrived = threading.Event()

    def on_sample(sample: Sample) -> None:
        got.append(sample.payload)
        arrived.set()

    handle = d.bus(receiver).subscribe(sub_key or key, on_sample)
    try:
        _settle()
        if owner != sender:
            d.bus(owner).publish(key, b"owner", reliable=True)
            assert arrived.wait(5), f"{owner}'s own put on {key} never reached {receiver}"
        d.bus(sender).publish(key, b"sender", reliable=True)
        deadline = time.monotonic() + (REFUSED_WAIT_S if owner != sender else 5)
        while b"sender" not in got and time.monotonic() < deadline:
            time.sleep(0.02)
        return b"sender" in got
    finally:
        handle.close()


def answered(
    d: Deployment, *, querier: str, server: str, serve_key: str, query_key: str | None = None
) -> tuple[bool, int]:
    """Whether ``querier``'s query on ``query_key`` gets ``server``'s answer on ``serve_key``;
    also how many queries reached the server."""
    assert querier != server, "a session answers its own queries without the router"
    reached: list[str] = []

    def on_query(query: Query) -> None:
        reached.append(query.key)
        query.reply(b"answer")

    handle = d.bus(server).serve(serve_key, on_query)
    try:
        _settle()
        replies = d.bus(querier).query(query_key or serve_key, b"x", timeout=QUERY_TIMEOUT_S)
        return any(r.ok and r.payload == b"answer" for r in replies), len(reached)
    finally:
        handle.close()


def token_seen(d: Deployment, *, declarer: str, watcher: str, key: str) -> bool:
    """Whether ``declarer``'s liveliness token on ``key`` is seen by ``watcher``."""
    assert declarer != watcher, "a session sees its own tokens without the router"
    token = d.bus(declarer).declare_token(key)
    try:
        _settle()
        return key in d.bus(watcher).alive(key, timeout=QUERY_TIMEOUT_S)
    finally:
        token.close()


# ---------------------------------------------------------------- authentication


@pytest.mark.parametrize(
    "user, password",
    [(None, None), ("client", "not-the-password"), ("mallory", "anything"), ("client", "")],
    ids=["no-credentials", "wrong-password", "unknown-user", "empty-password"],
)
def test_a_client_without_the_right_credentials_is_refused(
    deployment: Deployment, tmp_path: Path, user: str | None, password: str | None
) -> None:
    settings = ZenohSettings(connect=[deployment.endpoint])
    if user is not None:
        path = tmp_path / "password"
        path.write_text(f"{password}\n")
        settings = ZenohSettings(connect=[deployment.endpoint], user=user, password_file=path)
        if not password:
            with pytest.raises(ValueError, match="is empty"):
                open_session(settings)
            return
    with pytest.raises(zenoh.ZError, match="cannot join the Zenoh router"):
        open_session(settings)


def test_the_right_credentials_get_in(deployment: Deployment) -> None:
    assert deployment.bus(access.CLIENT).alive(keys.alive(keys.ANY), timeout=0.5) == []


# ---------------------------------------------------------------- the probes of issue 14


@pytest.mark.parametrize("querier", [access.CLIENT, access.GATEWAY, access.TOOLS, access.VLM])
def test_only_the_coordinator_asks_the_navigator_to_drive(
    deployment: Deployment, querier: str
) -> None:
    navigate = keys.navigate("bot1")
    ok, reached = answered(deployment, querier=querier, server=access.NAVIGATOR, serve_key=navigate)
    assert (ok, reached) == (False, 0)
    ok, reached = answered(
        deployment, querier=access.COORDINATOR, server=access.NAVIGATOR, serve_key=navigate
    )
    assert (ok, reached) == (True, 1)


@pytest.mark.parametrize(
    "querier",
    [access.CLIENT, access.GATEWAY, access.TOOLS, access.COORDINATOR, "bridge-bot2"],
)
def test_only_the_navigator_sends_goals_to_the_robot(deployment: Deployment, querier: str) -> None:
    for robot_side in (access.SIMULATOR, "bridge-bot1"):
        for key in (BOT1.action.send_goal, BOT1.action.get_result):
            ok, reached = answered(deployment, querier=querier, server=robot_side, serve_key=key)
            assert (ok, reached) == (False, 0), (robot_side, key)
    ok, reached = answered(
        deployment,
        querier=access.NAVIGATOR,
        server="bridge-bot1",
        serve_key=BOT1.action.send_goal,
    )
    assert (ok, reached) == (True, 1)


@pytest.mark.parametrize(
    "querier, allowed",
    [(access.NAVIGATOR, True), (access.COORDINATOR, True), (access.CLIENT, False)],
)
def test_navigator_and_coordinator_may_cancel_and_read_the_goal_status(
    deployment: Deployment, querier: str, allowed: bool
) -> None:
    cancel = answered(
        deployment, querier=querier, server=access.SIMULATOR, serve_key=BOT1.action.cancel_goal
    )
    status = answered(
        deployment, querier=querier, server=access.SIMULATOR, serve_key=BOT1.action.status
    )
    assert cancel == (allowed, int(allowed))
    assert status == (allowed, int(allowed))


@pytest.mark.parametrize(
    "forger", [access.CLIENT, access.GATEWAY, access.GROUNDING, access.VLM, "bridge-bot1"]
)
def test_a_forged_navigation_result_is_refused(deployment: Deployment, forger: str) -> None:
    key = keys.nav_result("bot1", "r1")
    assert not delivered(
        deployment, sender=forger, receiver=access.COORDINATOR, key=key, owner=access.NAVIGATOR
    )


@pytest.mark.parametrize(
    "forger", [access.CLIENT, access.GATEWAY, access.NAVIGATOR, access.TOOLS, access.SIMULATOR]
)
def test_a_forged_request_event_is_refused(deployment: Deployment, forger: str) -> None:
    key = keys.request_events("bot1", "r1")
    assert not delivered(
        deployment,
        sender=forger,
        receiver=access.CLIENT if forger != access.CLIENT else access.GATEWAY,
        key=key,
        owner=access.COORDINATOR,
        sub_key=keys.request_events("bot1"),
    )


# ---------------------------------------------------------------- each service its own keys

IMPOSTORS: dict[str, tuple[str, str, str]] = {
    # name: (impostor, the key's querier, key)
    "vlm answers grounding": (access.VLM, access.COORDINATOR, keys.grounding_goal()),
    "grounding answers vlm": (access.GROUNDING, access.COORDINATOR, keys.vlm_locate()),
    "grounding answers vlm describe": (access.GROUNDING, access.COORDINATOR, keys.vlm_describe()),
    "gateway answers submit": (access.GATEWAY, access.CLIENT, keys.requests("bot1")),
    "client answers status": (access.CLIENT, access.GATEWAY, keys.robot_status("bot1")),
    "gateway answers history": (access.GATEWAY, access.CLIENT, keys.request_history("bot1")),
    "navigator answers record": (access.NAVIGATOR, access.GATEWAY, keys.request("bot1", "r1")),
    "coordinator answers bot1 goals": (access.COORDINATOR, access.NAVIGATOR, BOT1.action.send_goal),
    "bridge-bot2 answers bot1 goals": ("bridge-bot2", access.NAVIGATOR, BOT1.action.send_goal),
    "client answers sim pose": (access.CLIENT, access.TOOLS, keys.sim_pose("bot1")),
}


@pytest.mark.parametrize("case", sorted(IMPOSTORS))
def test_nobody_answers_a_queryable_of_another(deployment: Deployment, case: str) -> None:
    impostor, querier, key = IMPOSTORS[case]
    assert answered(deployment, querier=querier, server=impostor, serve_key=key) == (False, 0)


OWNERS: dict[str, tuple[str, str, str]] = {
    # name: (owner, querier, key): the same keys, answered by their owner
    "grounding": (access.GROUNDING, access.COORDINATOR, keys.grounding_goal()),
    "vlm": (access.VLM, access.COORDINATOR, keys.vlm_locate()),
    "vlm describe": (access.VLM, access.COORDINATOR, keys.vlm_describe()),
    "vlm choose": (access.VLM, access.COORDINATOR, keys.vlm_choose()),
    "submit": (access.COORDINATOR, access.CLIENT, keys.requests("bot1")),
    "status of all": (access.COORDINATOR, access.GATEWAY, keys.robot_status("bot1")),
    "record": (access.COORDINATOR, access.TOOLS, keys.request("bot1", "r1")),
    "cancel": (access.COORDINATOR, access.CLIENT, keys.request_cancel("bot1", "r1")),
    "history": (access.COORDINATOR, access.GATEWAY, keys.request_history("bot1")),
    "sim pose": (access.SIMULATOR, access.TOOLS, keys.sim_pose("bot1")),
    "latched map": ("bridge-bot1", access.GROUNDING, BOT1.map),
}


@pytest.mark.parametrize("case", sorted(OWNERS))
def test_owners_answer_their_queryables(deployment: Deployment, case: str) -> None:
    owner, querier, key = OWNERS[case]
    assert answered(deployment, querier=querier, server=owner, serve_key=key) == (True, 1)


def test_listing_every_robot_status_reaches_the_coordinator(deployment: Deployment) -> None:
    ok, reached = answered(
        deployment,
        querier=access.GATEWAY,
        server=access.COORDINATOR,
        serve_key=keys.robot_status("bot1"),
        query_key=keys.robot_status(),
    )
    assert (ok, reached) == (True, 1)


def test_a_bridge_publishes_only_its_own_robot(deployment: Deployment) -> None:
    for key in BOT1.images:
        assert not delivered(
            deployment,
            sender="bridge-bot2",
            receiver=access.COORDINATOR,
            key=key,
            owner="bridge-bot1",
        )
    assert delivered(
        deployment,
        sender="bridge-bot1",
        receiver=access.COORDINATOR,
        key=BOT1.images[0],
        owner="bridge-bot1",
    )


@pytest.mark.parametrize("forger", [access.CLIENT, access.GATEWAY, access.NAVIGATOR])
def test_only_the_coordinator_tells_vlm_to_give_up(deployment: Deployment, forger: str) -> None:
    key = keys.vlm_cancel("r1")
    assert not delivered(
        deployment,
        sender=forger,
        receiver=access.VLM,
        key=key,
        owner=access.COORDINATOR,
        sub_key=keys.vlm_cancel(),
    )


def test_events_and_progress_still_flow_to_who_may_hear_them(deployment: Deployment) -> None:
    events = keys.request_events("bot1", "r2")
    for receiver in (access.GATEWAY, access.CLIENT, access.TOOLS):
        assert delivered(
            deployment, sender=access.COORDINATOR, receiver=receiver, key=events,
            owner=access.COORDINATOR,
        )  # fmt: skip
    progress = keys.nav_progress("bot1", "r2")
    assert delivered(
        deployment, sender=access.NAVIGATOR, receiver=access.COORDINATOR, key=progress,
        owner=access.NAVIGATOR,
    )  # fmt: skip


@pytest.mark.parametrize(
    "declarer, service",
    [
        (access.CLIENT, "coordinator"),
        (access.VLM, "navigator"),
        (access.GATEWAY, "coordinator"),
        (access.SIMULATOR, "grounding"),
    ],
)
def test_a_service_declares_only_its_own_liveliness(
    deployment: Deployment, declarer: str, service: str
) -> None:
    key = keys.alive(service, "impostor-1")
    assert not token_seen(deployment, declarer=declarer, watcher=access.TOOLS, key=key)
    assert token_seen(deployment, declarer=service, watcher=access.TOOLS, key=key)


def overheard(d: Deployment, *, listener: str, publisher: str, witness: str, key: str) -> bool:
    """Whether ``listener`` hears ``publisher``'s put on ``key`` that ``witness`` (who may
    subscribe) receives."""
    heard: dict[str, threading.Event] = {listener: threading.Event(), witness: threading.Event()}

    def setter(seen: threading.Event) -> Callable[[Sample], None]:
        return lambda _sample: seen.set()

    handles = [d.bus(who).subscribe(key, setter(seen)) for who, seen in heard.items()]
    try:
        _settle()
        d.bus(publisher).publish(key, b"frame", reliable=True)
        assert heard[witness].wait(5), f"{witness} never heard {publisher} on {key}"
        return heard[listener].wait(REFUSED_WAIT_S)
    finally:
        for handle in handles:
            handle.close()


def test_the_bridges_routes_are_seen_by_the_tools_only(deployment: Deployment) -> None:
    route = "@/0123456789abcdef/@ros2_lv/MP/bot1§tf/tf2_msgs::msg::dds_::TFMessage_"
    assert token_seen(deployment, declarer="bridge-bot1", watcher=access.TOOLS, key=route)
    assert not token_seen(deployment, declarer="bridge-bot1", watcher=access.CLIENT, key=route)
    assert not token_seen(deployment, declarer=access.CLIENT, watcher=access.TOOLS, key=route)


@pytest.mark.parametrize("identity", [access.CLIENT, access.GATEWAY, access.TOOLS, access.VLM])
def test_other_apps_see_no_camera_but_the_pages_colour_and_no_router_internals(
    deployment: Deployment, identity: str
) -> None:
    # The camera images are an asset: the coordinator hears them, and the gateway the colour
    # topic the chat page shows (never the depth); nobody else.
    for key in BOT1.images:
        shown = identity == access.GATEWAY and key == BOT1.color
        heard = overheard(
            deployment,
            listener=identity,
            publisher=access.SIMULATOR,
            witness=access.COORDINATOR,
            key=key,
        )
        assert heard == shown, f"{identity} {'does not hear' if shown else 'hears'} {key}"
    # Nor the router's admin space (its sessions and configuration); a session answers for
    # its own admin space itself.
    bus = deployment.bus(identity)
    own = f"@/{bus.session.info.zid()}/"
    replies = bus.query("@/**", timeout=QUERY_TIMEOUT_S)
    assert [r.key for r in replies if not r.key.startswith(own)] == []


@pytest.mark.parametrize("service", [access.VLM, access.COORDINATOR, access.GATEWAY])
def test_a_container_healthcheck_works_as_its_own_service(
    deployment: Deployment, service: str
) -> None:
    # As compose runs it: `python -m shared.health <service>`, this host's instances.
    instance = f"{host_instance_prefix()}4242"
    token = deployment.bus(service).declare_token(keys.alive(service, instance))
    try:
        _settle()
        assert probe(service, zenoh_settings=deployment.settings(service), timeout=2) == []
    finally:
        token.close()
    assert probe(service, zenoh_settings=deployment.settings(service), timeout=0.5) != []


def test_a_bridge_style_publisher_reaches_the_coordinator_and_its_cache_answers(
    deployment: Deployment,
) -> None:
    # zenoh-bridge-ros2dds routes a topic with a declared AdvancedPublisher (a latched one with a
    # cache and publisher detection) and reads DDS only while it hears of a matching subscriber.
    import zenoh.ext

    conf = zenoh_config(deployment.settings("bridge-bot1"))
    conf.insert_json5("timestamping/enabled", "true")  # the bridge runs with it on
    got: list[Sample] = []
    arrived = threading.Event()

    def on_sample(sample: Sample) -> None:
        got.append(sample)
        arrived.set()

    with zenoh.open(conf) as bridge:
        latched = zenoh.ext.declare_advanced_publisher(
            bridge,
            BOT1.tf_static,
            cache=zenoh.ext.CacheConfig(max_samples=1),
            publisher_detection=True,
        )
        images = bridge.declare_publisher(BOT1.images[0])
        matched = threading.Event()
        listener = images.declare_matching_listener(
            lambda status: matched.set() if status.matching else None
        )
        try:
            latched.put(b"latest")  # before anyone listens: only the cache has it
            coordinator = deployment.bus(access.COORDINATOR)
            [reply] = fetch_latched(coordinator, BOT1.tf_static, timeout=3)
            assert (reply.key, reply.payload) == (BOT1.tf_static, b"latest")
            handle = coordinator.subscribe(BOT1.images[0], on_sample)
            try:
                assert matched.wait(5), "the bridge never heard of the coordinator's subscriber"
                images.put(b"frame")
                assert arrived.wait(5) and got[0].payload == b"frame"
            finally:
                handle.close()
        finally:
            # zenoh's stubs lack these types
            listener.undeclare()  # type: ignore[no-untyped-call]
            images.undeclare()  # type: ignore[no-untyped-call]
            latched.undeclare()  # type: ignore[no-untyped-call]


@pytest.mark.parametrize("config", ["missing.json5", "broken.json5"])
def test_the_python_router_refuses_a_bad_configuration_clearly(tmp_path: Path, config: str) -> None:
    (tmp_path / "broken.json5").write_text('{ access_control: { enabled: "yes" } }')
    env = {k: v for k, v in os.environ.items() if not k.startswith("LANGNAV_")}
    env["LANGNAV_ROUTER_CONFIG"] = str(tmp_path / config)
    env["LANGNAV_ROUTER_LISTEN"] = f'["tcp/127.0.0.1:{free_port()}"]'
    done = subprocess.run(
        [sys.executable, "-m", "tooling.router"],
        env=env,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 1
    assert "cannot start the Zenoh router" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.timeout(90)
def test_the_real_bridge_gets_in_with_its_generated_configuration_only(
    deployment: Deployment, bridge_binary: str, tmp_path: Path
) -> None:
    # What compose's bridge runs: bridge.json5 plus bot1's credentials (make zenoh-access).
    base = Path(__file__).resolve().parents[2] / "deploy" / "bridge" / "bridge.json5"
    robot = ROBOTS[0]
    password = access.password_file(deployment.secrets, "bridge-bot1").read_text().strip()
    generated = tmp_path / "bridge-bot1.json5"
    generated.write_text(json.dumps(access.bridge_config(base, robot, password)))
    env = {**os.environ, "ROS_DISTRO": "jazzy", "RUST_LOG": "warn"}
    tools = deployment.bus(access.TOOLS)

    def run_bridge(config: Path) -> subprocess.Popen[bytes]:
        command = [bridge_binary, "-c", str(config), "--namespace", "/bot1"]
        command += ["--connect", deployment.endpoint, "--domain", str(random.randrange(100, 200))]
        command += ["--cfg", "plugins/ros2dds/ros_localhost_only:true"]
        return subprocess.Popen(
            command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )

    refused = run_bridge(base)
    try:
        assert refused.wait(timeout=30) != 0  # no credentials: it cannot join and exits
    finally:
        refused.kill()
    admitted = run_bridge(generated)
    try:
        wait_until(
            lambda: bool(tools.alive(access.BRIDGE_ROUTES, timeout=0.5)),
            timeout=30,
            what="the bridge's liveliness token",
        )
        assert admitted.poll() is None
    finally:
        admitted.terminate()
        admitted.wait(timeout=10)


# ---------------------------------------------------------------- two routers, meshed

BEHIND = ("bridge-bot1", access.SIMULATOR, access.VLM)
"""The robot's own router serves bot1's robot side and the vlm; the edge router the rest."""


@pytest.fixture(scope="module")
def mesh(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    """The edge box's router and a robot's own, meshed (Python routers: zenohd's engine)."""
    edge_port, robot_port = free_port(), free_port()
    edge, robot = f"tcp/127.0.0.1:{edge_port}", f"tcp/127.0.0.1:{robot_port}"
    secrets = tmp_path_factory.mktemp("zenoh-mesh")
    meshed = access.MeshedRouter(name="bot1", identities=BEHIND, listen=(robot,), connect=(edge,))
    config = access.write_deployment(
        secrets, ROBOTS, simulator=True, listen=[edge], meshed=[meshed]
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("LANGNAV_")}
    with ExitStack() as routers:
        for path, endpoint, port in (
            (config, edge, edge_port),
            (access.meshed_file(secrets, "bot1"), robot, robot_port),
        ):
            routed = env | {
                "LANGNAV_ROUTER_CONFIG": str(path),
                "LANGNAV_ROUTER_LISTEN": json.dumps([endpoint]),
            }
            routers.enter_context(_router("tooling.router", port, routed))
        deployed = Deployment(edge, secrets, elsewhere=dict.fromkeys(BEHIND, robot))
        try:
            yield deployed
        finally:
            deployed.close()


def test_each_side_logs_in_to_its_own_router_only(mesh: Deployment) -> None:
    edge, robot = mesh.endpoint, mesh.elsewhere[access.VLM]
    for identity, wrong in ((access.VLM, edge), (access.NAVIGATOR, robot), ("client", robot)):
        settings = mesh.settings(identity).model_copy(update={"connect": [wrong]})
        with pytest.raises(zenoh.ZError, match="cannot join"):
            open_session(settings)
    # The robot's router logs in to the edge's as router-bot1 and carries its side's tokens.
    vlm_token = keys.alive(access.VLM, "mesh-1")
    assert token_seen(mesh, declarer=access.VLM, watcher=access.COORDINATOR, key=vlm_token)


def test_the_request_paths_cross_the_link(mesh: Deployment) -> None:
    assert delivered(
        mesh,
        sender="bridge-bot1",
        receiver=access.COORDINATOR,
        key=BOT1.images[0],
        owner="bridge-bot1",
    )
    for querier, server, key in (
        (access.COORDINATOR, access.VLM, keys.vlm_locate()),
        (access.NAVIGATOR, "bridge-bot1", BOT1.action.send_goal),
        (access.COORDINATOR, access.SIMULATOR, BOT1.action.cancel_goal),
    ):
        assert answered(mesh, querier=querier, server=server, serve_key=key) == (True, 1), key


PATH_OWNERS = {
    keys.navigate("bot1"): (access.COORDINATOR, access.NAVIGATOR),
    BOT1.action.send_goal: (access.NAVIGATOR, "bridge-bot1"),
    keys.grounding_goal(): (access.COORDINATOR, access.GROUNDING),
    keys.vlm_locate(): (access.COORDINATOR, access.VLM),
}
"""Who asks, and who answers, each key below."""


@pytest.mark.parametrize(
    "querier, server, key",
    [
        # The robot's side cannot drive or pose as a service of the edge box, nor the reverse.
        (access.VLM, access.NAVIGATOR, keys.navigate("bot1")),
        (access.SIMULATOR, "bridge-bot1", BOT1.action.send_goal),
        (access.CLIENT, "bridge-bot1", BOT1.action.send_goal),
        (access.COORDINATOR, "bridge-bot1", BOT1.action.send_goal),
        (access.COORDINATOR, "bridge-bot1", keys.grounding_goal()),
        (access.COORDINATOR, access.GROUNDING, keys.vlm_locate()),
        ("bridge-bot2", "bridge-bot1", BOT1.action.send_goal),
    ],
    ids=lambda v: v.rsplit("/", 1)[-1] if "/" in v else v,
)
def test_a_forged_path_across_the_link_is_refused(
    mesh: Deployment, querier: str, server: str, key: str
) -> None:
    assert answered(mesh, querier=querier, server=server, serve_key=key) == (False, 0)
    owner_querier, owner = PATH_OWNERS[key]  # while the key's own path works
    assert answered(mesh, querier=owner_querier, server=owner, serve_key=key) == (True, 1)


def test_the_robot_side_forges_no_result_or_event_on_the_edge(mesh: Deployment) -> None:
    result = keys.nav_result("bot1", "r1")
    assert not delivered(
        mesh, sender=access.VLM, receiver=access.COORDINATOR, key=result, owner=access.NAVIGATOR
    )
    event = keys.request_events("bot1", "r1")
    assert not delivered(
        mesh,
        sender="bridge-bot1",
        receiver=access.GATEWAY,
        key=event,
        owner=access.COORDINATOR,
        sub_key=keys.request_events("bot1"),
    )
