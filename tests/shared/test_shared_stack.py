"""The local launcher: log tails, and supervision of real processes (the ``e2e`` ones).

The supervision tests run the whole system (``Stack``, and ``python -m tooling.stack`` as
``make run`` does) on free loopback ports, kill its processes with SIGKILL and watch the
launcher reap them, bring them back, or give up and stop everything.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from shared import keys
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.core.world import load_world
from tooling.procs import free_port, wait_until
from tooling.stack import Stack
from tooling.wiring import RestartPolicy, StackConfig

BACKOFF_S = 0.2


def test_log_tails_show_the_end_of_every_log(tmp_path: Path) -> None:
    (tmp_path / "vlm.log").write_text("x" * 50 + "the last words")
    (tmp_path / "coordinator.log").write_text("started\n")
    tails = Stack(StackConfig(log_dir=tmp_path)).log_tails(chars=14)
    assert tails == "--- coordinator.log\nstarted\n\n--- vlm.log\nthe last words"


def test_log_tails_without_a_log_dir_say_where_the_logs_went() -> None:
    assert "terminal" in Stack(StackConfig()).log_tails()


def test_several_robots_start_side_by_side_in_the_world_run() -> None:
    env = Stack(
        StackConfig(robots=("bot1", "bot2"), env={"LANGNAV_SIM_WORLD": "house"})
    ).environment()
    starts = json.loads(env["LANGNAV_SIM_START_POSES"])
    world = load_world("house")
    assert starts["bot1"] == world.robot.start.model_dump()
    assert (
        math.dist(
            (starts["bot1"]["x"], starts["bot1"]["y"]), (starts["bot2"]["x"], starts["bot2"]["y"])
        )
        > 0.44
    )
    assert json.loads(env["LANGNAV_GATEWAY_EXAMPLE_REQUESTS"])[0] == world.cases[0].prompt


def test_start_poses_and_examples_given_are_kept_and_one_robot_gets_none() -> None:
    given = {"LANGNAV_SIM_START_POSES": "{}", "LANGNAV_GATEWAY_EXAMPLE_REQUESTS": "[]"}
    env = Stack(StackConfig(robots=("bot1", "bot2"), env=given)).environment()
    assert {k: env[k] for k in given} == given
    assert "LANGNAV_SIM_START_POSES" not in Stack(StackConfig()).environment()


def _state(pid: int) -> str | None:
    """Return the process state letter of ``pid`` (``Z``: a zombie), None once it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return None


def _reaped(pid: int) -> bool:
    return _state(pid) is None


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    running = Stack(
        StackConfig(
            router_port=free_port(),
            gateway_port=free_port(),
            vlm_server_port=free_port(),
            log_dir=tmp_path_factory.mktemp("stack-logs"),
            restart=RestartPolicy(max_restarts=2, window_s=60.0, backoff_s=BACKOFF_S),
        )
    )
    try:
        running.start(timeout=90)
    except Exception:
        print(running.log_tails())  # noqa: T201 - test diagnostics
        raise
    yield running
    running.stop()


@pytest.fixture(scope="module")
def bus(stack: Stack) -> Iterator[ZenohBus]:
    with open_session(stack.session_settings()) as session:
        client = ZenohBus(session)
        yield client
        client.close()


def _kill_and_wait_back(stack: Stack, name: str, timeout: float = 30.0) -> int:
    """SIGKILL process ``name``; return its new pid once the stack has started it again."""
    old = stack.processes[name]
    restarts = stack.restarts.get(name, 0)
    stack.kill(name)
    wait_until(
        lambda: stack.restarts.get(name, 0) == restarts + 1,
        timeout=timeout,
        what=f"{name} restarted",
    )
    new = stack.processes[name]
    assert new.pid != old.pid and new.poll() is None
    assert old.returncode == -signal.SIGKILL
    assert _reaped(old.pid), f"{name}'s old process is {_state(old.pid)}"
    return new.pid


@pytest.mark.e2e
def test_a_killed_service_is_reaped_and_comes_back(stack: Stack, bus: ZenohBus) -> None:
    before = set(bus.alive(keys.alive("navigator"), timeout=2.0))
    _kill_and_wait_back(stack, "navigator")

    def new_token() -> bool:
        return bool(set(bus.alive(keys.alive("navigator"), timeout=1.0)) - before)

    wait_until(new_token, timeout=30, what="the restarted navigator's liveliness token")
    assert not stack.failed.is_set()
    log = (stack.config.log_dir or Path()) / "navigator.log"
    assert "--- langnav.stack: restarting navigator" in log.read_text(errors="replace")


@pytest.mark.e2e
def test_a_killed_router_comes_back_and_the_services_rejoin(stack: Stack, bus: ZenohBus) -> None:
    _kill_and_wait_back(stack, "router")

    def coordinator_seen() -> bool:
        try:
            health = httpx.get(f"{stack.config.gateway_url}/health", timeout=2.0).json()
        except httpx.HTTPError:
            return False
        return bool(health.get("coordinators"))

    # The gateway sees a coordinator only through the new router: both reconnected.
    wait_until(coordinator_seen, timeout=45, what="the gateway seeing a coordinator again")
    wait_until(
        lambda: bool(bus.alive(keys.alive("vlm"), timeout=1.0)),
        timeout=30,
        what="vlm's token through the new router",
    )


@pytest.mark.e2e
def test_a_service_killed_for_good_stays_down_until_restarted(stack: Stack) -> None:
    old = stack.processes["grounding"]
    stack.kill("grounding", restart=False)
    wait_until(lambda: _reaped(old.pid), timeout=10, what="grounding reaped")
    time.sleep(4 * BACKOFF_S + 2 * 0.1)  # past its backoff and two supervisor looks
    assert stack.processes["grounding"] is old and stack.restarts.get("grounding", 0) == 0
    stack.restart("grounding")
    assert stack.processes["grounding"].poll() is None
    assert stack.restarts["grounding"] == 1
    assert not stack.failed.is_set()


@pytest.mark.e2e
def test_a_service_that_keeps_crashing_makes_the_stack_give_up(stack: Stack) -> None:
    # max_restarts=2: two kills are restarted (with a longer backoff each), the third is not.
    for _ in range(2):
        _kill_and_wait_back(stack, "vlm")
    last = stack.processes["vlm"]
    stack.kill("vlm")
    wait_until(stack.failed.is_set, timeout=10, what="the stack giving up")
    assert stack.failure is not None and "vlm exited 3 times" in stack.failure
    assert "killed by SIGKILL" in stack.failure
    time.sleep(4 * BACKOFF_S)
    assert stack.processes["vlm"] is last and _reaped(last.pid)


def _children(pid: int) -> list[int]:
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


def _cmdline(pid: int) -> list[str]:
    return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")


def _wait_for_line(log: Path, text: str, proc: subprocess.Popen[bytes], timeout: float) -> None:
    def seen() -> bool:
        if proc.poll() is not None and text not in log.read_text(errors="replace"):
            raise AssertionError(f"the launcher exited ({proc.returncode}) before {text!r}")
        return text in log.read_text(errors="replace")

    try:
        wait_until(seen, timeout=timeout, what=repr(text))
    except TimeoutError:
        print(log.read_text(errors="replace")[-5000:])  # noqa: T201 - test diagnostics
        raise


@pytest.mark.e2e
@pytest.mark.timeout(180)
def test_make_run_restarts_a_crash_then_gives_up_and_stops_everything(tmp_path: Path) -> None:
    log = tmp_path / "launcher.log"
    command = [
        sys.executable,
        "-m",
        "tooling.stack",
        f"--router-port={free_port()}",
        f"--gateway-port={free_port()}",
        f"--vlm-server-port={free_port()}",
        "--max-restarts=1",
        f"--restart-backoff={BACKOFF_S}",
    ]
    with open(log, "wb") as out:
        launcher = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT)
    children: list[int] = []
    try:
        _wait_for_line(log, "langnav is up", launcher, timeout=120)
        children = _children(launcher.pid)
        [navigator] = [c for c in children if _cmdline(c)[1:3] == ["-m", "navigator"]]
        os.kill(navigator, signal.SIGKILL)
        _wait_for_line(log, "restarted navigator", launcher, timeout=20)
        assert _reaped(navigator)
        [again] = [c for c in _children(launcher.pid) if _cmdline(c)[1:3] == ["-m", "navigator"]]
        assert again != navigator
        os.kill(again, signal.SIGKILL)
        code = launcher.wait(timeout=60)
        text = log.read_text(errors="replace")
        assert code == 1, text[-3000:]
        assert "navigator exited (killed by SIGKILL); restarting it in 0.2 s" in text
        assert "giving up after 1 restarts" in text and "stopping langnav" in text
        for child in [*children, again]:
            assert _reaped(child), f"{_cmdline(child)} is still {_state(child)}"
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait(timeout=10)
        for child in children:
            if _state(child) not in (None, "Z"):
                os.kill(child, signal.SIGKILL)


@pytest.mark.e2e
@pytest.mark.timeout(180)
def test_ctrl_c_stops_make_run_cleanly_and_restarts_nothing(tmp_path: Path) -> None:
    log = tmp_path / "launcher.log"
    command = [
        sys.executable,
        "-m",
        "tooling.stack",
        f"--router-port={free_port()}",
        f"--gateway-port={free_port()}",
        f"--vlm-server-port={free_port()}",
        f"--restart-backoff={BACKOFF_S}",
    ]
    with open(log, "wb") as out:
        # A group of its own, as a terminal's: Ctrl-C reaches the launcher and every child.
        launcher = subprocess.Popen(
            command, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    children: list[int] = []
    try:
        _wait_for_line(log, "langnav is up", launcher, timeout=120)
        children = _children(launcher.pid)
        os.killpg(launcher.pid, signal.SIGINT)
        code = launcher.wait(timeout=60)
        text = log.read_text(errors="replace")
        assert code == 0, text[-3000:]
        said = [line for line in text.splitlines() if "langnav.stack" in line]
        assert said and not [line for line in said if "restart" in line], said
        for child in children:
            assert _reaped(child), f"{_cmdline(child)} is still {_state(child)}"
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait(timeout=10)
        for child in children:
            if _state(child) not in (None, "Z"):
                os.kill(child, signal.SIGKILL)


@pytest.mark.skipif(sys.platform != "linux", reason="prctl(PR_SET_PDEATHSIG) is Linux's")
def test_a_child_of_a_launcher_killed_by_sigkill_stops_too() -> None:
    # As make run's services: nobody is left to stop them, so they must stop themselves.
    script = (
        "import sys, time\n"
        "from tooling.procs import popen_tied\n"
        "child = popen_tied([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
        "print(child.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    launcher = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE)
    child = 0
    try:
        assert launcher.stdout is not None
        child = int(launcher.stdout.readline())
        assert _state(child) not in (None, "Z")
        launcher.kill()
        launcher.wait(timeout=10)
        wait_until(lambda: _reaped(child), timeout=10, what="the orphaned child to stop")
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait(timeout=10)
        if child and not _reaped(child):
            os.kill(child, signal.SIGKILL)
        if launcher.stdout is not None:
            launcher.stdout.close()
