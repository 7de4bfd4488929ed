"""compose.yaml for real: profile ``sim`` as containers on a Docker engine, through the gateway.

The stack is a Compose project of this module's own (conftest.py: how it is prepared, started
and removed; a skip where no engine answers or the images are not built). The checks: the chat
page and the API answer with the key; a request through the containerized gateway ends
``succeeded``; the coordinator's container killed (SIGKILL to its init, from the host) is
brought back by its restart policy, and the next request succeeds; each container's memory
(``docker stats``) is printed against the 150 MiB budget.

Not ``docker kill``: the engine takes it for an operator's stop, after which no restart policy
restarts the container (``always`` included; measured on Docker 20.10). A crash, an OOM kill or
a kill from outside Docker is what the policy is for, and what this test does.
"""

from __future__ import annotations

import json
import os
import re
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import TYPE_CHECKING

import httpx
import pytest

from shared.messages import RequestStage

if TYPE_CHECKING:
    from .conftest import ComposeProject

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

PROMPT = "Reach the person"  # in view from the world's start pose
MEMORY_BUDGET_MIB = 150.0
KILLED = "coordinator"
SERVICES = ("router", "vlm", "grounding", "navigator", "coordinator", "gateway", "sim_robot")


@pytest.fixture(scope="module")
def project(
    compose_stack: Callable[..., AbstractContextManager[ComposeProject]],
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[ComposeProject]:
    tmp: Path = tmp_path_factory.mktemp("containers")
    # The drive is real, just faster.
    with compose_stack(tmp, "sim", {"LANGNAV_SIM_SPEED": "4.0"}) as project:
        yield project


def test_chat_page_and_api_answer_with_the_key(project: ComposeProject) -> None:
    with httpx.Client(base_url=project.gateway_url, timeout=10) as client:
        page = client.get("/")
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        assert client.get("/api/v1/robots").status_code == 401
    with project.http() as client:
        robots = client.get("/api/v1/robots")
        assert robots.status_code == 200, robots.text
        assert [r["robot"] for r in robots.json()] == ["bot1"]


def test_request_through_the_containers_succeeds(project: ComposeProject) -> None:
    record = project.request_ends(PROMPT)
    assert record.stage is RequestStage.SUCCEEDED, record
    assert record.reply and "person" in record.reply.lower()


def inspect(project: ComposeProject, container: str) -> tuple[str, int, int]:
    """Return a container's health status, restart count and init's host pid."""
    fields = "{{.State.Health.Status}} {{.RestartCount}} {{.State.Pid}}"
    done = project.docker("inspect", "--format", fields, container)
    assert done.returncode == 0, done.stderr
    status, restarts, pid = done.stdout.split()
    return status, int(restarts), int(pid)


def health(project: ComposeProject, container: str) -> tuple[str, int]:
    """Return a container's health status and restart count."""
    status, restarts, _ = inspect(project, container)
    return status, restarts


def test_killed_container_is_restarted_and_the_next_request_succeeds(
    project: ComposeProject,
) -> None:
    container = project.container(KILLED)
    status, restarts, pid = inspect(project, container)
    assert status == "healthy" and pid > 0, (status, pid)
    os.kill(pid, signal.SIGKILL)
    # The restart policy starts the same container again; it is healthy once its token is back.
    deadline = time.monotonic() + 90
    status, count = health(project, container)
    while not (count > restarts and status == "healthy") and time.monotonic() < deadline:
        time.sleep(1)
        status, count = health(project, container)
    assert count == restarts + 1 and status == "healthy", (status, count)
    record = project.request_ends(PROMPT)
    assert record.stage is RequestStage.SUCCEEDED, record


_UNITS = {"B": 1 / 2**20, "KiB": 1 / 2**10, "MiB": 1.0, "GiB": 2**10, "kB": 1e3 / 2**20,
          "MB": 1e6 / 2**20, "GB": 1e9 / 2**20}  # fmt: skip


def mebibytes(usage: str) -> float:
    """Parse the used half of docker stats' MemUsage (``"61.2MiB / 23.5GiB"``) in MiB."""
    m = re.fullmatch(r"([\d.]+)\s*([A-Za-z]+)", usage.split("/")[0].strip())
    assert m is not None and m[2] in _UNITS, usage
    return float(m[1]) * _UNITS[m[2]]


def test_memory_per_container_against_the_budget(
    project: ComposeProject, capsys: pytest.CaptureFixture[str]
) -> None:
    ids = {service: project.container(service) for service in SERVICES}
    done = project.docker(
        "stats", "--no-stream", "--format", "{{json .}}", *ids.values(), timeout=60
    )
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
