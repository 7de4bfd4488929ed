"""compose.yaml's stack on a Docker engine, for the container tests (test_deploy_containers*.py).

``make test`` prepares them (``make containers``): an engine (as root, Debian's docker.io
installed and dockerd started when none answers) and the images of profile sim (``make
images``: the bases, upstream's or their local stand-ins, then the services'; profile
robot-sim's add the bridge's: ``make images PROFILE=robot-sim``). Where no engine answers, or
the images are not built, the tests skip and say which ``make images`` builds them.

Each test module runs its stack as a Compose project of its own (not the user's ``make up``
one) on free loopback ports, with credentials made for it in a temporary folder (an override
file points the router, the secrets and the bridge's configuration there) and its own journal
volume, removed at the end.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from shared.messages import RequestRecord
from shared.settings import ZenohSettings
from tooling import access
from tooling.procs import free_port, wait_until
from tooling.wiring import IDENTITIES

REPO = Path(__file__).resolve().parents[2]
BASES = REPO / "deploy" / "images" / "bases.sh"
API_KEY = "containers-e2e-key"
ROBOT = "bot1"


def docker(*args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    """Run the docker CLI."""
    return subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout)


@dataclass(frozen=True)
class ComposeProject:
    """A stack under test: how to run compose on it, and where its gateway and router answer."""

    compose: list[str]
    env: dict[str, str]
    gateway_url: str
    router_port: int
    secrets: Path

    def run(self, *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
        """Run a compose command on this project."""
        return subprocess.run(
            [*self.compose, *args], env=self.env, capture_output=True, text=True, timeout=timeout
        )

    def docker(self, *args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
        """Run the docker CLI (on this project's containers)."""
        return docker(*args, timeout=timeout)

    def container(self, service: str) -> str:
        """Return the id of ``service``'s container."""
        done = self.run("ps", "--all", "--quiet", service)
        assert done.returncode == 0 and done.stdout.strip(), done.stderr
        return done.stdout.split()[0]

    def http(self) -> httpx.Client:
        """Return a client of the gateway's API with the key."""
        headers = {"Authorization": f"Bearer {API_KEY}"}
        return httpx.Client(base_url=self.gateway_url, headers=headers, timeout=10)

    def session_settings(self, identity: str) -> ZenohSettings:
        """Return how this test joins the stack's router (its published port) as ``identity``."""
        return ZenohSettings(
            connect=[f"tcp/127.0.0.1:{self.router_port}"],
            mode="client",
            listen=[],
            user=identity,
            password_file=access.password_file(self.secrets, identity),
        )

    def submit(self, text: str) -> str:
        """Send ``text`` to the robot through the gateway's REST API; return the request id."""
        with self.http() as client:
            sent = client.post(f"/api/v1/robots/{ROBOT}/requests", json={"text": text})
        assert sent.status_code == 202, sent.text
        return str(sent.json()["request_id"])

    def record(self, request_id: str) -> RequestRecord:
        """Return the request's record as the gateway has it now."""
        with self.http() as client:
            got = client.get(f"/api/v1/robots/{ROBOT}/requests/{request_id}")
        assert got.status_code == 200, got.text
        return RequestRecord.model_validate(got.json())

    def until(
        self, request_id: str, done: Callable[[RequestRecord], bool], *, timeout: float, what: str
    ) -> RequestRecord:
        """Poll the request's record until ``done`` holds; return that record."""
        deadline = time.monotonic() + timeout
        while True:
            record = self.record(request_id)
            if done(record):
                return record
            if time.monotonic() > deadline:
                raise AssertionError(f"no {what} within {timeout:g} s: {record}")
            time.sleep(0.25)

    def request_ends(self, text: str, timeout: float = 90) -> RequestRecord:
        """Send ``text`` and return the request's terminal record."""
        request_id = self.submit(text)
        return self.until(request_id, lambda r: r.stage.terminal, timeout=timeout, what="end")


def compose_command() -> list[str]:
    """The Compose CLI: LANGNAV_COMPOSE_CLI (``make test`` sets it) or ``docker compose``."""
    cli = os.environ.get("LANGNAV_COMPOSE_CLI")
    if cli and Path(cli).is_file():
        return [cli]
    if docker("compose", "version").returncode == 0:
        return ["docker", "compose"]
    pytest.skip("no Compose CLI: `make test` builds it (make compose-cli)")


def base_images(bases: Sequence[str], profile: str) -> dict[str, str]:
    """The base images ``make images`` resolved (their variables for compose), or skip."""
    done = subprocess.run(
        [str(BASES), "--check", *bases], capture_output=True, text=True, timeout=60
    )
    if done.returncode == 3:
        pytest.skip(
            f"the images are not built ({done.stderr.strip()}): "
            f"`make images PROFILE={profile}` builds them"
        )
    assert done.returncode == 0, done.stderr
    return dict(line.split("=", 1) for line in done.stdout.split())


def write_project_files(
    tmp: Path, settings: Mapping[str, str], services: Mapping[str, Any]
) -> tuple[Path, Path]:
    """Write the env file, the credentials (simulator's included) and the override file."""
    env_file = tmp / ".env"
    env_file.write_text("".join(f"{name}={value}\n" for name, value in settings.items()))
    secrets = tmp / "secrets"
    made = subprocess.run(
        [
            sys.executable, "-m", "tooling.access", "generate", "--out", str(secrets),
            "--env-file", str(env_file), "--listen", "tcp/0.0.0.0:7447",
            "--dictionary", "/etc/zenoh/secrets/users.txt",
            "--bridge-config", str(REPO / "deploy" / "bridge" / "bridge.json5"), "--simulator",
        ],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    override = tmp / "compose.override.yaml"
    override.write_text(
        json.dumps(
            {
                "services": {
                    "router": {"volumes": [f"{secrets}:/etc/zenoh/secrets:ro"]},
                    # The bridge's configuration with its credentials (profiles robot*).
                    "bridge": {
                        "volumes": [
                            f"{secrets}/bridge-{ROBOT}.json5:/etc/zenoh/bridge.json5:ro",
                        ]
                    },
                    **services,
                },
                "secrets": {
                    f"zenoh_{name}": {"file": str(secrets / f"{name}.password")}
                    for name in IDENTITIES
                },
            }
        )
    )
    return env_file, override


def _ready(project: ComposeProject) -> bool:
    return httpx.get(f"{project.gateway_url}/health", timeout=5).status_code == 200


@contextmanager
def compose_up(
    tmp: Path,
    profile: str,
    settings: Mapping[str, str],
    *,
    bases: Sequence[str] = ("python", "zenoh"),
    services: Mapping[str, Any] | None = None,
) -> Iterator[ComposeProject]:
    """Bring ``profile`` up with ``settings`` (.env lines; the keys and ports are added), wait
    until the gateway is ready, yield the project and remove it all at the end."""
    compose = compose_command()
    images = base_images(bases, profile)
    gateway_port, router_port = free_port(), free_port()
    env_file, override = write_project_files(
        tmp,
        {
            "LANGNAV_GATEWAY_API_KEY": API_KEY,
            "LANGNAV_VLM_API_KEY": "containers-e2e-vlm",
            "LANGNAV_EDGE_GATEWAY_BIND": f"127.0.0.1:{gateway_port}",
            "LANGNAV_EDGE_ROUTER_BIND": f"127.0.0.1:{router_port}",
            "LANGNAV_EDGE_BRIDGE_ROUTER": f"127.0.0.1:{router_port}",
            "LANGNAV_EDGE_BRIDGE_ADMIN_PORT": str(free_port()),
            **settings,
        },
        services or {},
    )
    name = f"langnav-e2e-{profile}-{os.getpid()}"
    env = {k: os.environ[k] for k in ("PATH", "HOME") if k in os.environ} | images
    command = [
        *compose, "--project-name", name, "--project-directory", str(REPO),
        "-f", str(REPO / "compose.yaml"), "-f", str(override),
        "--env-file", str(env_file), "--profile", profile,
    ]  # fmt: skip
    project = ComposeProject(
        command, env, f"http://127.0.0.1:{gateway_port}", router_port, tmp / "secrets"
    )
    try:
        # --build: the images of the sources under test (docker build's cache: seconds when
        # `make images` built them).
        up = project.run(
            "up", "--detach", "--build", "--wait", "--wait-timeout", "150", timeout=200
        )
        if up.returncode != 0:
            logs = project.run("logs", "--tail", "40").stdout
            pytest.fail(f"compose up failed: {up.stderr[-3000:]}\n{logs[-6000:]}")
        # Healthy is live (the gateway's /health/live); ready is /health's 200.
        try:
            wait_until(lambda: _ready(project), timeout=60, what="the gateway's /health ok")
        except TimeoutError as exc:
            health = httpx.get(f"{project.gateway_url}/health", timeout=5).text
            logs = project.run("logs", "--tail", "40").stdout
            pytest.fail(f"{exc}: {health}\n{logs[-6000:]}")
        yield project
    finally:
        down = project.run("down", "--volumes", "--remove-orphans", "--timeout", "10", timeout=120)
        assert down.returncode == 0, down.stderr


@pytest.fixture(scope="session")
def compose_stack() -> Callable[..., AbstractContextManager[ComposeProject]]:
    """Return :func:`compose_up`, or skip when no Docker engine answers."""
    if shutil.which("docker") is None or docker("info").returncode != 0:
        pytest.skip(
            "no Docker engine answers: `make test` as root installs and starts one "
            "(deploy/images/engine.sh); elsewhere start Docker first"
        )
    return compose_up
