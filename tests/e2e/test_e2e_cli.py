"""The ``langnav`` command and ``examples/follow_events.py`` against the whole system.

One stack of two robots started as ``make run`` starts it (``--robot bot1 --robot bot2``, no
start poses: the launcher puts them side by side). The command runs as a user runs it, in its
own process, through the gateway; Ctrl-C is a real SIGINT. The example follows every robot's
events over Zenoh as the ``client`` user from yet another process. The tests run in order on
the one stack: bot1 drives to the mailbox and stays there, bot2's two requests are canceled,
and the history test pages through those two.
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tooling import access
from tooling.procs import free_port
from tooling.stack import Stack
from tooling.wiring import StackConfig

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(400)]

ROOT = Path(__file__).resolve().parents[2]
LANGNAV = Path(sys.executable).with_name("langnav")
EXAMPLE = ROOT / "examples" / "follow_events.py"


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    stack = Stack(
        StackConfig(
            router_port=free_port(),
            gateway_port=free_port(),
            vlm_server_port=free_port(),
            robots=("bot1", "bot2"),
            log_dir=tmp_path_factory.mktemp("logs-cli"),
            # Real time, as make run: a 5 m drive takes ~20 s, time enough to start a cancel
            # (a command's start-up alone took 10 s on a loaded machine).
        )
    )
    try:
        stack.start(timeout=150)
    except (TimeoutError, RuntimeError):
        pytest.fail(f"the stack did not start:\n{stack.log_tails()}")
    yield stack
    stack.stop()


class Lines:
    """A child process whose stdout lines are read as they come, each wait bounded."""

    def __init__(self, command: list[str], env: dict[str, str]) -> None:
        self.proc = subprocess.Popen(
            command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.seen: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def until(self, wanted: Any, *, timeout: float) -> str:
        """Return the first next line for which ``wanted(line)`` holds."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._queue.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                break
            self.seen.append(line)
            if wanted(line):
                return line
        raise AssertionError(f"no such line within {timeout:g} s; saw {self.seen[-20:]}")

    def finish(self, *, timeout: float) -> tuple[int, list[str], str]:
        """Wait for the exit; return its status, every stdout line and stderr."""
        code = self.proc.wait(timeout=timeout)
        self._reader.join(timeout=5)
        while not self._queue.empty():
            line = self._queue.get_nowait()
            if line is not None:
                self.seen.append(line)
        assert self.proc.stdout is not None and self.proc.stderr is not None
        err = self.proc.stderr.read()
        self.proc.stdout.close()
        self.proc.stderr.close()
        return code, self.seen, err


def cli_env(stack: Stack) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("LANGNAV_")}
    return {**env, "LANGNAV_GATEWAY_URL": stack.config.gateway_url}


def langnav(stack: Stack, *args: str, timeout: float = 120.0) -> tuple[int, list[dict[str, Any]]]:
    """Run ``langnav ARGS --json``; return its exit status and its JSON lines."""
    done = subprocess.run(
        [str(LANGNAV), *args, "--json"],
        env=cli_env(stack),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return done.returncode, [json.loads(line) for line in done.stdout.splitlines()]


TOLD = {"canceled": (3, "canceled"), "succeeded": (0, "succeeded")}
"""What a stopped request's command must say, by how the request really ended."""


def ending(stack: Stack, robot: str, request_id: str) -> str:
    """Return how a request ended, from its record (it has ended)."""
    url = f"{stack.config.gateway_url}/api/v1/robots/{robot}/requests/{request_id}"
    stage: str = httpx.get(url, timeout=10).json()["stage"]
    return stage


def wait_idle(stack: Stack, robot: str) -> dict[str, Any]:
    """Return the robot's status once it has no active request (bounded)."""
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        code, lines = langnav(stack, "robots")
        assert code == 0, lines
        [status] = [line for line in lines if line.get("robot") == robot]
        if status["active_request"] is None:
            return status
    raise AssertionError(f"{robot} stayed busy")


def test_robots_lists_both_robots_started_apart(stack: Stack) -> None:
    code, lines = langnav(stack, "robots")
    assert code == 0
    robots = {line["robot"]: line for line in lines if line["type"] == "robot"}
    assert sorted(robots) == ["bot1", "bot2"]
    p1, p2 = robots["bot1"]["pose"], robots["bot2"]["pose"]
    assert math.hypot(p1["x"] - p2["x"], p1["y"] - p2["y"]) > 0.5
    assert lines[-1]["type"] == "outcome" and lines[-1]["exit_status"] == 0


def test_say_follows_a_request_to_its_arrival_and_the_example_sees_every_event(
    stack: Stack,
) -> None:
    assert stack.secrets_dir is not None
    example_env = {
        **cli_env(stack),
        "LANGNAV_ZENOH_CONNECT": json.dumps([stack.config.router_endpoint]),
        "LANGNAV_ZENOH_USER": access.CLIENT,
        "LANGNAV_ZENOH_PASSWORD_FILE": str(access.password_file(stack.secrets_dir, access.CLIENT)),
    }
    follower = Lines([sys.executable, str(EXAMPLE), "--json"], example_env)
    try:
        follower.until(lambda line: line.startswith("following "), timeout=30)
        code, lines = langnav(stack, "say", "Reach the mailbox", "--robot", "bot1", timeout=180)
        outcome = lines[-1]
        assert (code, outcome["outcome"]) == (0, "succeeded"), lines[-3:]
        events = [line["event"] for line in lines if line["type"] == "event"]
        request_id = outcome["request_id"]
        assert [e["seq"] for e in events] == list(range(len(events)))
        stages = [e["stage"] for e in events]
        assert stages[0] == "accepted" and stages[-1] == "succeeded"
        assert "navigating" in stages
        assert any(e["progress"] for e in events)
        # The example, in its own process over Zenoh, saw the same events.
        follower.until(lambda line: '"succeeded"' in line and request_id in line, timeout=30)
        seen = [json.loads(line) for line in follower.seen[1:]]
        ours = sorted(e["seq"] for e in seen if e["request_id"] == request_id)
        assert ours == [e["seq"] for e in events]
    finally:
        follower.proc.send_signal(signal.SIGINT)
        code, _, err = follower.finish(timeout=15)
    assert code == 0, err


def test_ctrl_c_cancels_the_request_and_says_the_robot_confirmed_its_stop(stack: Stack) -> None:
    # bot1 waits at the mailbox now: bot2 goes for the person.
    say = Lines(
        [str(LANGNAV), "say", "Reach the person", "--robot", "bot2", "--json"], cli_env(stack)
    )
    say.until(lambda line: '"progress": {' in line, timeout=60)
    say.proc.send_signal(signal.SIGINT)
    code, lines, err = say.finish(timeout=60)
    outcome = json.loads(lines[-1])
    assert (code, outcome["outcome"]) == (3, "canceled"), (lines[-3:], err)
    assert "stopping the robot" in err
    assert json.loads(lines[-2])["event"]["stage"] == "canceled"
    before = wait_idle(stack, "bot2")["pose"]
    time.sleep(1.0)  # nothing to await: the robot must simply not move
    after = wait_idle(stack, "bot2")["pose"]
    assert math.hypot(after["x"] - before["x"], after["y"] - before["y"]) < 0.01


def test_cancel_stops_a_request_made_over_rest(stack: Stack) -> None:
    wait_idle(stack, "bot2")
    url = f"{stack.config.gateway_url}/api/v1/robots/bot2/requests"
    submitted = httpx.post(url, json={"text": "Reach the person"}, timeout=10)
    assert submitted.status_code == 202, submitted.text
    request_id = submitted.json()["request_id"]
    # At once: the request is still on its way to the robot, or driving (a long way yet),
    # unless the command's own start-up outlasts the drive on a loaded machine.
    code, lines = langnav(stack, "cancel", request_id, "--robot", "bot2")
    told = [(line.get("event") or line).get("message") for line in lines]
    assert lines[0]["type"] == "cancel_reply", told
    assert lines[-1]["request_id"] == request_id
    # What the command says is what happened: on a loaded machine the robot may arrive first.
    assert (code, lines[-1]["outcome"]) == TOLD[ending(stack, "bot2", request_id)], told


def test_history_pages_a_robots_requests_newest_first(stack: Stack) -> None:
    code, first = langnav(stack, "history", "--robot", "bot2", "--limit", "1")
    assert code == 0, first
    [record] = [line for line in first if line["type"] == "record"]
    [page] = [line for line in first if line["type"] == "page"]
    assert record["text"] == "Reach the person"
    assert record["stage"] in ("canceled", "succeeded")  # the cancel's race with the arrival
    assert page["next_before"] is not None
    code, older = langnav(
        stack, "history", "--robot", "bot2", "--before", repr(page["next_before"])
    )
    assert code == 0, older
    records = [line for line in older if line["type"] == "record"]
    assert [(r["text"], r["stage"]) for r in records] == [("Reach the person", "canceled")]


def test_exit_statuses_of_a_refusal_and_of_no_gateway(stack: Stack) -> None:
    code, lines = langnav(stack, "say", "Reach the mailbox", "--robot", "nobody")
    assert (code, lines[-1]["outcome"]) == (5, "refused")
    code, lines = langnav(stack, "cancel", "no-such-request", "--robot", "bot1")
    assert (code, lines[-1]["outcome"]) == (5, "refused")
    nowhere = f"http://127.0.0.1:{free_port()}"
    code, lines = langnav(stack, "robots", "--gateway", nowhere)
    assert (code, lines[-1]["outcome"]) == (6, "unreachable")


def test_a_message_that_starts_no_request_ends_with_its_reply(stack: Stack) -> None:
    code, lines = langnav(stack, "say", "Where are you?", "--robot", "bot1")
    [reply] = [line for line in lines if line["type"] == "reply"]
    assert (code, lines[-1]["outcome"]) == (0, "succeeded"), lines
    assert reply["intent"] == "where" and lines[-1]["message"] == reply["text"]


def test_saying_stop_waits_for_the_robot_to_confirm_it(stack: Stack) -> None:
    wait_idle(stack, "bot2")
    url = f"{stack.config.gateway_url}/api/v1/robots/bot2/requests"
    submitted = httpx.post(url, json={"text": "Reach the person"}, timeout=10)
    assert submitted.status_code == 202, submitted.text
    record = f"{url}/{submitted.json()['request_id']}"
    deadline = time.monotonic() + 60
    while (stage := httpx.get(record, timeout=10).json()["stage"]) != "navigating":
        assert stage not in ("succeeded", "failed", "canceled"), httpx.get(record).json()
        assert time.monotonic() < deadline, "the request never started navigating"
        time.sleep(0.1)
    code, lines = langnav(stack, "say", "stop", "--robot", "bot2")
    [reply] = [line for line in lines if line["type"] == "reply"]
    assert reply["intent"] == "stop"
    stage = ending(stack, "bot2", submitted.json()["request_id"])
    assert (code, lines[-1]["outcome"]) == TOLD[stage], lines[-3:]
    if stage == "canceled":
        assert reply["request_id"] == submitted.json()["request_id"]
