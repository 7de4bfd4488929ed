"""interrupt_on_signals: a tool unwinds (every ``finally`` runs) on SIGINT and SIGTERM;
wait_for_stop sees a signal whichever thread it reached; Workers log a failed job and are
waited for, bounded."""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from shared.runtime import Workers

# Waits in asyncio.run, as the evaluator does on a websocket; says "ready" once it waits,
# "unwinding" when its finally starts (a cleanup that takes a while) and "unwound" at its end.
TOOL = """
import asyncio, sys, time
from shared.runtime import interrupt_on_signals

interrupt_on_signals()

async def wait():
    print("ready", flush=True)
    await asyncio.sleep(60)

try:
    asyncio.run(wait())
except KeyboardInterrupt:
    sys.exit(130)
finally:
    print("unwinding", flush=True)
    time.sleep(0.5)
    print("unwound", flush=True)
"""


@contextmanager
def running(program: str) -> Iterator[subprocess.Popen[str]]:
    """Run ``program`` in a Python child until it says "ready"; kill it at the end."""
    child = subprocess.Popen(
        [sys.executable, "-c", program], stdout=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL
    )
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "ready"
        yield child
    finally:
        child.kill()
        child.communicate(timeout=10)


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_unwinds_a_tool_waiting_in_asyncio(signum: int, code: int) -> None:
    with running(TOOL) as tool:
        assert tool.stdout is not None
        tool.send_signal(signum)
        assert tool.stdout.readline().strip() == "unwinding"
        tool.send_signal(signum)  # a second one does not break off the cleanup
        out, _ = tool.communicate(timeout=10)
    assert tool.returncode == code
    assert out.strip() == "unwound"


# A service's main thread in wait_for_stop, with the signal blocked there so the kernel must
# hand it to the other thread, as it may hand it to one of Zenoh's: the main thread still stops.
SERVICE = """
import signal, threading, time
from shared.runtime import wait_for_stop

def ready_once_handled():
    # "ready" only once wait_for_stop has its handlers: a signal before that would kill us.
    for _ in range(1000):  # 10 s at most
        if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
            print("ready", flush=True)
            return
        time.sleep(0.01)
    print("no handler", flush=True)

threading.Thread(target=threading.Event().wait, daemon=True).start()
signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
threading.Thread(target=ready_once_handled, daemon=True).start()
wait_for_stop()
print("stopped", flush=True)
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_wait_for_stop_sees_a_signal_another_thread_received(signum: int) -> None:
    with running(SERVICE) as service:
        service.send_signal(signum)
        out, _ = service.communicate(timeout=10)
    assert out.strip() == "stopped"
    assert service.returncode == 0


def test_logged_user_text_cannot_forge_lines_or_control_the_terminal() -> None:
    import io
    import logging

    from shared.settings import EscapingFormatter, escape_control

    assert escape_control("go\nINFO forged line") == "go\\nINFO forged line"
    assert escape_control("\x1b[2J\x07\x00 \u2028 \ud800 ok é") == (
        "\\x1b[2J\\x07\\x00 \\u2028 \\ud800 ok é"
    )
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    handler.setFormatter(EscapingFormatter("%(levelname)s %(message)s"))
    logger = logging.getLogger("test.escape")
    logger.addHandler(handler)
    logger.propagate = False
    try:
        logger.warning("request: %s", "a\nERROR fake\r\x1b]0;pwned\x07")
        try:
            raise ValueError("boom")
        except ValueError:
            logger.exception("failed")
    finally:
        logger.removeHandler(handler)
    lines = stream.getvalue().splitlines()
    assert lines[0] == "WARNING request: a\\nERROR fake\\r\\x1b]0;pwned\\x07"
    assert lines[1] == "ERROR failed"
    assert lines[2].startswith("Traceback")  # the traceback keeps its lines


WAIT_S = 5.0


@pytest.mark.parametrize("max_workers", [None, 2])
def test_workers_log_a_failed_job_and_close_once_every_job_ended(
    max_workers: int | None, caplog: pytest.LogCaptureFixture
) -> None:
    workers = Workers(logging.getLogger("test.workers"), max_workers=max_workers)
    release, ran = threading.Event(), threading.Event()

    def fail() -> None:
        raise RuntimeError("boom")

    def held() -> None:
        assert release.wait(WAIT_S)
        ran.set()

    workers.spawn("failing-job", fail)
    workers.spawn("held-job", held)
    assert not workers.close(0.05)  # the held job outlives the bound: said so, not waited for
    release.set()
    assert workers.close(WAIT_S) and ran.is_set()
    (record,) = [r for r in caplog.records if r.name == "test.workers"]
    assert record.getMessage() == "failing-job failed" and record.exc_info is not None


def occupy(workers: Workers) -> threading.Event:
    """Hold a worker of ``workers`` with a job, once it runs, until the event returned is set."""
    release, started = threading.Event(), threading.Event()

    def held() -> None:
        started.set()
        assert release.wait(WAIT_S)

    workers.spawn("held", held)
    assert started.wait(WAIT_S)
    return release


def test_a_pool_of_workers_runs_as_many_jobs_at_once_as_it_has_workers() -> None:
    workers = Workers(logging.getLogger("test.workers"), max_workers=1, prefix="pooled")
    release = occupy(workers)
    names: list[str] = []
    workers.spawn("second", lambda: names.append(threading.current_thread().name))
    assert names == []  # waits for the one worker
    release.set()
    assert workers.close(WAIT_S)
    assert len(names) == 1 and names[0].startswith("pooled")


def test_a_closed_pool_drops_the_jobs_still_queued() -> None:
    workers = Workers(logging.getLogger("test.workers"), max_workers=1)
    release = occupy(workers)
    ran: list[str] = []
    workers.spawn("queued", lambda: ran.append("queued"))
    assert not workers.close(0.05)
    release.set()
    assert workers.close(WAIT_S)  # the running job ended; the queued one was dropped
    with pytest.raises(RuntimeError):  # a closed pool takes no more
        workers.spawn("late", lambda: ran.append("late"))
    assert ran == []
