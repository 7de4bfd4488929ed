"""Processes and ports on this machine: what the launcher, the tests and the benchmarks share.

:func:`popen_tied` starts a child that dies with its parent; :func:`service_process` runs one
for a test (``python -m <service>`` or a command line), ready once a check such as
:func:`token_up` holds, and stops it at the end; :func:`router_process` runs a Python Zenoh
router (``python -m tooling.router``) for a test module; :func:`free_port`,
:func:`port_open`, :func:`http_ok` and :func:`wait_until` are the loopback checks and the
bounded poll everything waits with.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import IO

from shared import keys
from shared.bus import Bus

_GIVEN: set[int] = set()


def free_port() -> int:
    """Return a TCP port on 127.0.0.1 that was free a moment ago, never one given before.

    The kernel may hand out a port just released again: two calls in a row (two routers'
    ports) could then get the same one, and the second router fails to listen.
    """
    for _ in range(100):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        if port not in _GIVEN:
            _GIVEN.add(port)
            return port
    raise RuntimeError("no TCP port on 127.0.0.1 that was not given already, in 100 tries")


def wait_until(predicate: Callable[[], bool], *, timeout: float, what: str) -> None:
    """Poll ``predicate`` every 50 ms until it holds; raise ``TimeoutError`` naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")


def port_open(port: int) -> bool:
    """Whether something accepts TCP connections on 127.0.0.1:``port``."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def http_ok(url: str) -> bool:
    """Whether ``url`` answers 2xx."""
    try:
        with urllib.request.urlopen(url, timeout=1.0) as resp:  # noqa: S310 - loopback only
            return 200 <= int(resp.status) < 300
    except (urllib.error.URLError, OSError):
        return False


_PR_SET_PDEATHSIG = 1
_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform == "linux" else None


def _die_with_parent() -> None:
    # Runs in the child between fork and exec: only a C call, nothing that takes a lock.
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def popen_tied(
    command: Sequence[str],
    *,
    env: Mapping[str, str] | None = None,
    stdout: int | IO[bytes] | None = None,
    stderr: int | IO[bytes] | None = None,
    stdin: int | IO[bytes] | None = None,
) -> subprocess.Popen[bytes]:
    """Start ``command`` so that it gets SIGTERM when the launcher dies, even by ``kill -9``.

    Without it a killed ``make run`` (or a test run stopped by its timeout) leaves every service
    running, the simulated robot driving on, with nobody to stop it. Linux only (``prctl``);
    the signal follows the thread that started the child, so start children from a thread that
    lives as long as they should.
    """
    return subprocess.Popen(  # noqa: PLW1509 - _die_with_parent takes no lock
        command, env=env, stdout=stdout, stderr=stderr, stdin=stdin, preexec_fn=_die_with_parent
    )


@contextmanager
def service_process(
    command: str | Sequence[str],
    *,
    router: str | None = None,
    env: Mapping[str, str | None] | None = None,
    inherit: bool = True,
    ready: Callable[[], bool] | None = None,
    what: str | None = None,
    timeout: float = 30.0,
    stop_signal: int = signal.SIGTERM,
    stdout: int | IO[bytes] | None = None,
    stderr: int | IO[bytes] | None = None,
) -> Iterator[subprocess.Popen[bytes]]:
    """Run a process for a test (:func:`popen_tied`, stdin closed); yield it once ``ready`` holds.

    ``command``: a Python module to run with ``-m``, or a whole command line. ``router``: the
    Zenoh endpoint it joins (``LANGNAV_ZENOH_CONNECT``); ``env``: variables set over this
    process's own (``inherit``; None unsets one). Exiting before it is ready fails at once, with
    its exit code; ``ready`` not holding within ``timeout`` s fails naming ``what``. On leaving,
    one still running gets ``stop_signal`` and is killed if it has not stopped within 10 s.
    """
    argv = [sys.executable, "-m", command] if isinstance(command, str) else list(command)
    environment = dict(os.environ) if inherit else {}
    if router is not None:
        environment["LANGNAV_ZENOH_CONNECT"] = json.dumps([router])
    for name, value in (env or {}).items():
        if value is None:
            environment.pop(name, None)
        else:
            environment[name] = value
    proc = popen_tied(argv, env=environment, stdout=stdout, stderr=stderr, stdin=subprocess.DEVNULL)
    name = command if isinstance(command, str) else Path(argv[0]).name
    try:
        if ready is not None:

            def up() -> bool:
                if proc.poll() is not None:
                    raise RuntimeError(f"{name} exited with code {proc.returncode}")
                return ready()

            wait_until(up, timeout=timeout, what=what or f"{name} to be ready")
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(stop_signal)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)


def token_up(
    bus: Bus, service: str, instance: str | None = None, *, alone: bool = False
) -> Callable[[], bool]:
    """Return a check: is ``service``'s liveliness token (``instance``'s, if given) on ``bus``?
    ``alone``: and no other instance's (one that was stopped has withdrawn its own)."""

    def check() -> bool:
        tokens = bus.alive(keys.alive(service), timeout=1.0)
        if instance is None:
            return bool(tokens)
        mine = keys.alive(service, instance)
        return tokens == [mine] if alone else mine in tokens

    return check


@contextmanager
def router_process(port: int, *, timeout: float = 15.0) -> Iterator[str]:
    """Run a Python Zenoh router on 127.0.0.1:``port``; yield its endpoint once it listens."""
    endpoint = f"tcp/127.0.0.1:{port}"
    with service_process(
        "tooling.router",
        env={"LANGNAV_ROUTER_LISTEN": json.dumps([endpoint])},
        ready=partial(port_open, port),
        what=f"the router on {endpoint}",
        timeout=timeout,
    ):
        yield endpoint
