"""interrupt_on_signals: a tool unwinds (every ``finally`` runs) on SIGINT and SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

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


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_unwinds_a_tool_waiting_in_asyncio(signum: int, code: int) -> None:
    tool = subprocess.Popen(
        [sys.executable, "-c", TOOL], stdout=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL
    )
    try:
        assert tool.stdout is not None
        assert tool.stdout.readline().strip() == "ready"
        tool.send_signal(signum)
        assert tool.stdout.readline().strip() == "unwinding"
        tool.send_signal(signum)  # a second one does not break off the cleanup
        out, _ = tool.communicate(timeout=10)
    finally:
        tool.kill()
    assert tool.returncode == code
    assert out.strip() == "unwound"
