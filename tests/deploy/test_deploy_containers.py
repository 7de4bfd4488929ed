"""compose.yaml for real: profile ``sim`` as containers on a Docker engine, through the gateway.

``make test`` prepares it (``make containers``): an engine (as root, Debian's docker.io installed
and dockerd started when none answers) and the images (``make images``: the bases, upstream's or
their local stand-ins, then the services'). Where no engine answers, or the images are not
built, the test skips and says so.

The stack runs as a project of its own (not the user's ``make up`` one) on free loopback ports,
with credentials made for it in a temporary folder (an override file points the router and the
secrets there) and its own journal volume, removed at the end. The checks: the chat page and
the API answer with the key; a request through the containerized gateway ends ``succeeded``;
the coordinator's container killed (SIGKILL to its init, from the host) is brought back by its
restart policy, and the next request succeeds; each container's memory (``docker stats``) is
printed against the 150 MiB budget.

Not ``docker kill``: the engine takes it for an operator's stop, after which no restart policy
restarts the container (``always`` included; measured on Docker 20.10). A crash, an OOM kill or
a kill from outside Docker is what the policy is for, and what this test does.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from shared.messages import RequestRecord, RequestStage
from shared.stack import free_port, wait_until

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

REPO = Path(__file__).resolve().parents[2]
BASES = REPO / "deploy" / "images" / "bases.sh"
API_KEY = "containers-e2e-key"
PROMPT = "Reach the person"  # in view from the world's start pose
MEMORY_BUDGET_MIB = 150.0
KILLED = "coordinator"
SERVICES = ("router", "vlm", "grounding", "navigator", "coordinator", "gateway", "sim_robot")
IDENTITIES = ("vlm", "grounding", "navigator", "coordinator", "gateway", "sim_robot")


@dataclass(frozen=True)
class Project:
    """The stack under test: how to run compose on it and where its gateway answers."""

    compose: list[str]
    env: dict[str, str]
    gateway_url: str

    def run(self, *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
        """Run a compose command on this project."""
        return subprocess.run(
            [*self.compose, *args], env=self.env, capture_output=True, text=True, timeout=timeout
        )

    def container(self, service: str) -> str:
        """Return the id of ``service``'s container."""
        done = self.run("ps", "--all", "--quiet", service)
        assert done.returncode == 0 and done.stdout.strip(), done.stderr
        return done.stdout.split()[0]


def docker(*args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    """Run the docker CLI."""
    return subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout)


def compose_command() -> list[str]:
    """The Compose CLI: LANGNAV_COMPOSE_CLI (``make test`` sets it) or ``docker compose``."""
    cli = os.environ.get("LANGNAV_COMPOSE_CLI")
    if cli and Path(cli).is_file():
        return [cli]
    if docker("compose", "version").returncode == 0:
        return ["docker", "compose"]
    pytest.skip("no Compose CLI: `make test` builds it (make compose-cli)")


def base_images() -> dict[str, str]:
    """The base images ``make images`` resolved (their variables for compose), or skip."""
    done = subprocess.run(
        [str(BASES), "--check", "python", "zenoh"], capture_output=True, text=True, timeout=60
    )
    if done.returncode == 3:
        pytest.skip(f"the images are not built ({done.stderr.strip()}): `make images` builds them")
    assert done.returncode == 0, done.stderr
    return dict(line.split("=", 1) for line in done.stdout.split())


def write_project_files(tmp: Path, gateway_port: int, router_port: int) -> tuple[Path, Path]:
    """Write the env file, the credentials and the override file; return both files."""
    env_file = tmp / ".env"
    env_file.write_text(
        f"LANGNAV_GATEWAY_API_KEY={API_KEY}\n"
        "LANGNAV_VLM_API_KEY=containers-e2e-vlm\n"
        f"LANGNAV_EDGE_GATEWAY_BIND=127.0.0.1:{gateway_port}\n"
        f"LANGNAV_EDGE_ROUTER_BIND=127.0.0.1:{router_port}\n"
        # The drive is real, just faster.
        "LANGNAV_SIM_SPEED=4.0\n"
    )
    secrets = tmp / "secrets"
    made = subprocess.run(
        [
            sys.executable, "-m", "shared.access", "generate", "--out", str(secrets),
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
                },
                "secrets": {
                    f"zenoh_{name}": {"file": str(secrets / f"{name}.password")}
                    for name in IDENTITIES
                },
            }
        )
    )
    return env_file, override


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Project]:
    if shutil.which("docker") is None or docker("info").returncode != 0:
        pytest.skip(
            "no Docker engine answers: `make test` as root installs and starts one "
            "(deploy/images/engine.sh); elsewhere start Docker first"
        )
    compose = compose_command()
    images = base_images()
    tmp = tmp_path_factory.mktemp("containers")
    gateway_port = free_port()
    env_file, override = write_project_files(tmp, gateway_port, free_port())
    name = f"langnav-e2e-{os.getpid()}"
    env = {k: os.environ[k] for k in ("PATH", "HOME") if k in os.environ} | images
    command = [
        *compose, "--project-name", name, "--project-directory", str(REPO),
        "-f", str(REPO / "compose.yaml"), "-f", str(override),
        "--env-file", str(env_file), "--profile", "sim",
    ]  # fmt: skip
    project = Project(command, env, f"http://127.0.0.1:{gateway_port}")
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
        wait_until(
            lambda: httpx.get(f"{project.gateway_url}/health", timeout=5).status_code == 200,
            timeout=60,
            what="the gateway's /health ok",
        )
        yield project
    finally:
        down = project.run("down", "--volumes", "--remove-orphans", "--timeout", "10", timeout=120)
        assert down.returncode == 0, down.stderr


def request_ends(project: Project, text: str, timeout: float = 90) -> RequestRecord:
    """Send ``text`` through the gateway's REST API and return the request's terminal record."""
    headers = {"Authorization": f"Bearer {API_KEY}"}
    with httpx.Client(base_url=project.gateway_url, headers=headers, timeout=10) as client:
        sent = client.post("/api/v1/robots/bot1/requests", json={"text": text})
        assert sent.status_code == 202, sent.text
        url = f"/api/v1/robots/bot1/requests/{sent.json()['request_id']}"
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            record = RequestRecord.model_validate(client.get(url).json())
            if record.stage.terminal:
                return record
            time.sleep(0.5)
    raise AssertionError(f"the request did not end within {timeout} s: {record}")


def test_chat_page_and_api_answer_with_the_key(project: Project) -> None:
    with httpx.Client(base_url=project.gateway_url, timeout=10) as client:
        page = client.get("/")
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        assert client.get("/api/v1/robots").status_code == 401
        robots = client.get("/api/v1/robots", headers={"Authorization": f"Bearer {API_KEY}"})
        assert robots.status_code == 200, robots.text
        assert [r["robot"] for r in robots.json()] == ["bot1"]


def test_request_through_the_containers_succeeds(project: Project) -> None:
    record = request_ends(project, PROMPT)
    assert record.stage is RequestStage.SUCCEEDED, record
    assert record.reply and "person" in record.reply.lower()


def inspect(container: str) -> tuple[str, int, int]:
    """Return a container's health status, restart count and init's host pid."""
    fields = "{{.State.Health.Status}} {{.RestartCount}} {{.State.Pid}}"
    done = docker("inspect", "--format", fields, container)
    assert done.returncode == 0, done.stderr
    status, restarts, pid = done.stdout.split()
    return status, int(restarts), int(pid)


def health(container: str) -> tuple[str, int]:
    """Return a container's health status and restart count."""
    status, restarts, _ = inspect(container)
    return status, restarts


def test_killed_container_is_restarted_and_the_next_request_succeeds(project: Project) -> None:
    container = project.container(KILLED)
    status, restarts, pid = inspect(container)
    assert status == "healthy" and pid > 0, (status, pid)
    os.kill(pid, signal.SIGKILL)
    # The restart policy starts the same container again; it is healthy once its token is back.
    deadline = time.monotonic() + 90
    status, count = health(container)
    while not (count > restarts and status == "healthy") and time.monotonic() < deadline:
        time.sleep(1)
        status, count = health(container)
    assert count == restarts + 1 and status == "healthy", (status, count)
    record = request_ends(project, PROMPT)
    assert record.stage is RequestStage.SUCCEEDED, record


_UNITS = {"B": 1 / 2**20, "KiB": 1 / 2**10, "MiB": 1.0, "GiB": 2**10, "kB": 1e3 / 2**20,
          "MB": 1e6 / 2**20, "GB": 1e9 / 2**20}  # fmt: skip


def mebibytes(usage: str) -> float:
    """Parse the used half of docker stats' MemUsage (``"61.2MiB / 23.5GiB"``) in MiB."""
    m = re.fullmatch(r"([\d.]+)\s*([A-Za-z]+)", usage.split("/")[0].strip())
    assert m is not None and m[2] in _UNITS, usage
    return float(m[1]) * _UNITS[m[2]]


def test_memory_per_container_against_the_budget(
    project: Project, capsys: pytest.CaptureFixture[str]
) -> None:
    ids = {service: project.container(service) for service in SERVICES}
    done = docker("stats", "--no-stream", "--format", "{{json .}}", *ids.values(), timeout=60)
    assert done.returncode == 0, done.stderr
    stats = {row["ID"][:12]: row for row in map(json.loads, done.stdout.splitlines())}
    lines = [f"memory per container (docker stats), budget {MEMORY_BUDGET_MIB:.0f} MiB:"]
    for service, container in ids.items():
        used = mebibytes(stats[container[:12]]["MemUsage"])
        assert used > 0, (service, stats[container[:12]])
        mark = "over budget" if used > MEMORY_BUDGET_MIB else "ok"
        lines.append(f"  {service:<12} {used:7.1f} MiB  {mark}")
    with capsys.disabled():
        print("\n" + "\n".join(lines))  # noqa: T201 - the figures this test reports
