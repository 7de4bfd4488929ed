"""Run the whole system as local processes: router, services and simulator.

``make run`` calls :func:`main`; the end-to-end tests use :class:`Stack` directly with free
loopback ports. Each process gets its settings through the same environment variables that
compose would set (``tooling.wiring``: :class:`StackConfig`, what each process is told).

Once up, a :class:`Stack` supervises its processes as compose's ``restart: unless-stopped``
does: one that exits (a crash, a ``kill -9``, the router included) is reaped at once and started
again after a backoff (:class:`RestartPolicy`, every step logged); one that keeps crashing
makes the stack give up (:attr:`Stack.failed`), and :func:`main` then stops everything and
exits non-zero. Tests take a process down for good with ``Stack.kill(name, restart=False)``.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import IO

from shared import keys
from shared.bus import Bus
from shared.messages import RobotStatus, decode
from shared.settings import ZenohSettings, configure_logging
from tooling import access
from tooling.procs import http_ok, popen_tied, port_open, wait_until
from tooling.wiring import (
    SERVICES,
    RestartPolicy,
    StackConfig,
    environment,
    identity_environment,
    session_settings,
    write_access,
)

log = logging.getLogger("langnav.stack")

SUPERVISE_PERIOD_S = 0.1
"""How often the supervisor looks for exited processes (and so reaps them)."""


class Stack:
    """Start, watch and stop the processes of one local system."""

    def __init__(self, config: StackConfig) -> None:
        self.config = config
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        """The running (or last) process of each name; a restart replaces it."""
        self.restarts: dict[str, int] = {}
        """How many times each process was started again."""
        self.failed = threading.Event()
        """Set when a process kept exiting and the stack gave up restarting it."""
        self.failure: str | None = None
        """Why the stack gave up, once :attr:`failed` is set."""
        self._commands: dict[str, list[str]] = {}
        self._environment: dict[str, str] | None = None
        self._pumps: list[threading.Thread] = []
        self._logs: dict[str, IO[bytes]] = {}
        # Supervision state, under _lock (the supervisor thread, kill(), restart(), stop()).
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._supervisor: threading.Thread | None = None
        self._held: set[str] = set()
        """Processes kill(restart=False) took down: left down until restart()."""
        self._down: set[str] = set()
        """Processes whose exit was seen and handled (a restart due, held or given up)."""
        self._due: dict[str, float] = {}
        self._exits: dict[str, deque[float]] = {}
        self.secrets_dir: Path | None = None
        """The run's credentials folder, once :meth:`start` wrote it."""
        self._own_secrets = False

    def environment(self) -> dict[str, str]:
        """Return the environment every process of this stack gets (identities aside)."""
        return environment(self.config, self.secrets_dir)

    def session_settings(self, identity: str = access.CLIENT) -> ZenohSettings:
        """Return how a process of ours (a test, a benchmark, the evaluator) joins this stack's
        router as ``identity`` (``access.CLIENT``: the public API; ``access.TOOLS``: also the
        simulator's keys); only once :meth:`start` wrote the credentials."""
        if self.secrets_dir is None:
            raise RuntimeError("the stack has no credentials yet: start() writes them")
        return session_settings(self.config, self.secrets_dir, identity)

    def start(self, *, timeout: float = 60.0) -> None:
        """Start everything and return once the system answers requests; stop all on failure."""
        try:
            self.secrets_dir, self._own_secrets = write_access(self.config)
            if self.config.router_command is not None:
                self._spawn_command("router", list(self.config.router_command))
            else:
                self._spawn("router", "tooling.router")

            def listening(port: int) -> bool:
                self._check_alive()  # a router that exits at once fails here, not at the timeout
                return port_open(port)

            wait_until(
                partial(listening, self.config.router_port), timeout=timeout, what="the router"
            )
            for router in self.config.meshed:
                self._spawn_command(access.router_identity(router.name), list(router.command))
                wait_until(
                    partial(listening, router.port),
                    timeout=timeout,
                    what=f"the meshed router {router.name}",
                )
            for name, command in self.config.extra_processes.items():
                self._spawn_command(name, list(command))
            for name in SERVICES:
                self._spawn(name, name)
            self._wait_ready(timeout)
        except BaseException:
            self.stop()
            raise
        self._supervisor = threading.Thread(target=self._supervise, name="supervisor", daemon=True)
        self._supervisor.start()

    def _spawn(self, name: str, module: str) -> None:
        self._spawn_command(name, [sys.executable, "-m", module])

    def _spawn_command(self, name: str, command: list[str]) -> None:
        self._commands[name] = command
        out: int | IO[bytes] = subprocess.PIPE
        if self.config.log_dir is not None:
            handle = self._logs.get(name)
            if handle is None:
                self.config.log_dir.mkdir(parents=True, exist_ok=True)
                handle = open(self.config.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
                self._logs[name] = handle
            out = handle
        if self._environment is None:
            self._environment = self.environment()  # once: a restart gets what the start got
        proc = popen_tied(
            command,
            env={**self._environment, **identity_environment(self.config, self.secrets_dir, name)},
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
        self.processes[name] = proc
        if proc.stdout is not None:
            pump = threading.Thread(target=_pump, args=(name, proc.stdout), daemon=True)
            pump.start()
            self._pumps.append(pump)

    def _check_alive(self) -> None:
        for name, proc in self.processes.items():
            if proc.poll() is not None:
                raise RuntimeError(f"{name} exited with code {proc.returncode} during start-up")

    def _wait_ready(self, timeout: float) -> None:
        from shared.zenoh_bus import ZenohBus, open_session

        deadline = time.monotonic() + timeout

        def remaining() -> float:
            return max(0.1, deadline - time.monotonic())

        def ready(check: Callable[[], bool]) -> Callable[[], bool]:
            def probe() -> bool:
                self._check_alive()
                return check()

            return probe

        c = self.config
        wait_until(
            ready(lambda: http_ok(f"http://127.0.0.1:{c.vlm_server_port}/v1/models")),
            timeout=remaining(),
            what="the simulated VLM server",
        )
        with open_session(self.session_settings()) as session:
            bus = ZenohBus(session)
            try:
                for service in ("vlm", "grounding", "navigator", "coordinator"):
                    wait_until(
                        ready(partial(_alive, bus, service)),
                        timeout=remaining(),
                        what=f"the {service} service",
                    )
                for robot in c.robots:
                    wait_until(
                        ready(partial(_frames_ok, bus, robot)),
                        timeout=remaining(),
                        what=f"camera frames of {robot}",
                    )
            finally:
                bus.close()
        wait_until(
            ready(lambda: http_ok(f"{c.gateway_url}/health")),
            timeout=remaining(),
            what="the gateway",
        )

    def log_tails(self, chars: int = 3000) -> str:
        """Return the end of each process's log (with ``log_dir``), to show why a start failed."""
        log_dir = self.config.log_dir
        if log_dir is None:
            return "(the processes log to this terminal)"
        return "\n".join(
            f"--- {log.name}\n{log.read_text(errors='replace')[-chars:]}"
            for log in sorted(log_dir.glob("*.log"))
        )

    def kill(self, name: str, sig: int = signal.SIGKILL, *, restart: bool = True) -> None:
        """Send ``sig`` to process ``name``; with ``restart=False`` it stays down until
        :meth:`restart` (the supervisor leaves it alone)."""
        with self._lock:
            if restart:
                self._held.discard(name)
            else:
                self._held.add(name)
            proc = self.processes[name]
            if proc.poll() is None:
                proc.send_signal(sig)

    def restart(self, name: str, *, timeout: float = 10.0) -> None:
        """Start process ``name`` again now (one held down by :meth:`kill` once it has exited,
        waiting up to ``timeout``); one that runs is left alone."""
        with self._lock:
            proc = self.processes[name]
            if name in self._held:
                proc.wait(timeout=timeout)
            elif proc.poll() is None:
                return
            self._held.discard(name)
            self._down.discard(name)
            self._due.pop(name, None)
            self._respawn(name, "restart() asked for it")

    def end_supervision(self) -> None:
        """Restart nothing from now on (safe in a signal handler; :meth:`stop` does it too)."""
        self._stopping.set()

    def _supervise(self) -> None:
        """Reap every process that exits, restart it after a backoff or give up (a thread)."""
        while not self._stopping.wait(SUPERVISE_PERIOD_S):
            with self._lock:
                if self._stopping.is_set():
                    return
                now = time.monotonic()
                for name in list(self.processes):
                    self._look_after(name, now)

    def _look_after(self, name: str, now: float) -> None:
        if name in self._down:
            due = self._due.get(name)
            if due is not None and now >= due and not self.failed.is_set():
                del self._due[name]
                self._respawn(name, "after its backoff")
            return
        code = self.processes[name].poll()  # reaps it: no zombie
        if code is None:
            return
        self._down.add(name)
        how = _exit_text(code)
        policy = self.config.restart
        if name in self._held:
            log.info("%s exited (%s); held down, not restarting it", name, how)
            return
        if policy is None or self.failed.is_set():
            why = "restarts are off" if policy is None else "the stack gave up"
            log.warning("%s exited (%s); not restarting it (%s)", name, how, why)
            return
        exits = self._exits.setdefault(name, deque())
        exits.append(now)
        while exits[0] < now - policy.window_s:
            exits.popleft()
        if len(exits) > policy.max_restarts:
            self.failure = (
                f"{name} exited {len(exits)} times within {policy.window_s:g} s (last: {how}); "
                f"giving up after {policy.max_restarts} restarts"
            )
            log.error("%s", self.failure)
            self.failed.set()
            return
        delay = min(policy.backoff_s * 2 ** (len(exits) - 1), policy.max_backoff_s)
        self._due[name] = now + delay
        log.warning(
            "%s exited (%s); restarting it in %.1f s (restart %d of at most %d within %g s)",
            name,
            how,
            delay,
            len(exits),
            policy.max_restarts,
            policy.window_s,
        )

    def _respawn(self, name: str, why: str) -> None:
        handle = self._logs.get(name)
        if handle is not None:
            handle.write(f"--- langnav.stack: restarting {name} ({why})\n".encode())
            handle.flush()
        try:
            self._spawn_command(name, self._commands[name])
        except OSError as exc:
            # Seen as one more exit on the next look: the backoff and the bound apply.
            log.error("could not start %s again: %s", name, exc)
            self._down.discard(name)
            return
        self._down.discard(name)
        self.restarts[name] = self.restarts.get(name, 0) + 1
        log.warning("restarted %s (pid %d, %s)", name, self.processes[name].pid, why)

    def stop(self, *, timeout: float = 10.0) -> None:
        """Stop every process: SIGINT in reverse start order, then SIGKILL after ``timeout``."""
        with self._lock:
            self._stopping.set()  # no restart from here on
        if self._supervisor is not None:
            self._supervisor.join(timeout=5)
        for proc in reversed(self.processes.values()):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for name, proc in reversed(self.processes.items()):
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop within %g s; killing it", name, timeout)
                proc.kill()
                proc.wait(timeout=5)
        for pump in self._pumps:
            pump.join(timeout=2)
        for handle in self._logs.values():
            handle.close()
        self._logs.clear()
        self.processes.clear()
        if self._own_secrets and self.secrets_dir is not None:
            shutil.rmtree(self.secrets_dir, ignore_errors=True)
            self.secrets_dir = None
            self._own_secrets = False

    def __enter__(self) -> Stack:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _alive(bus: Bus, service: str) -> bool:
    return bool(bus.alive(keys.alive(service), timeout=1.0))


def _frames_ok(bus: Bus, robot: str) -> bool:
    replies = bus.query(keys.robot_status(robot), timeout=1.0)
    return any(r.ok and decode(RobotStatus, r.payload).frames_ok for r in replies)


def _exit_text(code: int) -> str:
    """Say how a process ended from its Popen return code."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _pump(name: str, stream: IO[bytes]) -> None:
    """Copy a child's output to ours, each line prefixed with the child's name."""
    prefix = f"[{name}] ".encode()
    out = sys.stdout.buffer
    for line in iter(stream.readline, b""):
        out.write(prefix + line)
        out.flush()


def main(argv: Sequence[str] | None = None) -> None:
    """Run the whole system on the simulator until Ctrl-C (or until a process keeps crashing)."""
    parser = argparse.ArgumentParser(prog="langnav-stack", description=__doc__)
    parser.add_argument("--router-port", type=int, default=7447)
    parser.add_argument("--gateway-port", type=int, default=8000)
    parser.add_argument("--vlm-server-port", type=int, default=8001)
    parser.add_argument(
        "--robot",
        action="append",
        dest="robots",
        help="robot name (repeatable; several start side by side unless LANGNAV_SIM_START_POSES "
        "places them)",
    )
    parser.add_argument(
        "--world", help="simulated world: a shipped name or a .yaml path (LANGNAV_SIM_WORLD)"
    )
    default = RestartPolicy()
    parser.add_argument(
        "--max-restarts",
        type=int,
        default=default.max_restarts,
        help="restarts of one crashed process allowed within --restart-window (0: none); "
        "one more crash stops everything (default %(default)s)",
    )
    parser.add_argument("--restart-window", type=float, default=default.window_s, metavar="S")
    parser.add_argument("--restart-backoff", type=float, default=default.backoff_s, metavar="S")
    args = parser.parse_args(argv)
    configure_logging("INFO")
    stack = Stack(
        StackConfig(
            router_port=args.router_port,
            gateway_port=args.gateway_port,
            vlm_server_port=args.vlm_server_port,
            robots=tuple(args.robots or ["bot1"]),
            user_journal=True,
            env={"LANGNAV_SIM_WORLD": args.world} if args.world else {},
            restart=RestartPolicy(
                max_restarts=args.max_restarts,
                window_s=args.restart_window,
                backoff_s=args.restart_backoff,
            ),
        )
    )
    # Ctrl-C reaches the whole process group; ignore it until we are ready to stop cleanly,
    # and restart none of the processes it stops.
    stop = threading.Event()

    def on_signal(*_: object) -> None:
        stack.end_supervision()
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        stack.start(timeout=120.0)
    except (TimeoutError, RuntimeError) as exc:
        log.error("could not start langnav: %s", exc)
        raise SystemExit(1) from None
    log.info("langnav is up: chat at %s (Ctrl-C to stop)", stack.config.gateway_url)
    if stack.secrets_dir is not None:
        log.info(
            "other apps join Zenoh at %s with LANGNAV_ZENOH_USER=%s and "
            "LANGNAV_ZENOH_PASSWORD_FILE=%s (the evaluator and benchmarks: user %s, %s; "
            "made for this run only)",
            stack.config.router_endpoint,
            access.CLIENT,
            access.password_file(stack.secrets_dir, access.CLIENT),
            access.TOOLS,
            access.password_file(stack.secrets_dir, access.TOOLS),
        )
    # Polled, not one unbounded wait: a signal may land on another thread (shared.runtime).
    while not (stop.wait(timeout=0.2) or stack.failed.is_set()):
        pass
    if stack.failed.is_set():
        log.error("stopping langnav: %s", stack.failure)
        stack.stop()
        raise SystemExit(1)
    log.info("stopping langnav")
    stack.stop()


if __name__ == "__main__":
    main()
