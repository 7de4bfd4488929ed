"""Flood the vlm service as a burst of preempting requests does, and count what reaches the VLM.

N locate queries are sent as fast as Zenoh takes them, each followed by a cancel of the one
before on ``vlm/cancel/<id>`` (what the coordinator publishes when a request is preempted), to a
real ``python -m vlm`` on a real router. The VLM server is a boundary double speaking the OpenAI
chat-completions protocol: it works ``--delay-s`` on each call (a GPU VLM's time) unless the
client goes away first, which it notices at once, as vLLM does. Printed: how many calls reached
the VLM server and how many the proxy abandoned, the VLM's busy time, every answer's code, the
surviving (last) request's answer, and when the last answer came.

Issue 13 had 1000 rapid submits make ~830 VLM calls of cancelled requests (the VLM busy ~70 s)
and the surviving request fail on Zenoh's own query timeout.

Run: ``.venv/bin/python bench/vlm_flood.py [--locates N] [--delay-s S]``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter

import numpy as np
import zenoh
from pydantic import ValidationError

from shared import keys
from shared.messages import LocateQuery, ServiceError, decode, encode
from shared.ros.codec import RosCodec
from shared.ros.images import rgb_image
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from tooling.fake_vlm import Call, FakeVlmServer, Reply, openai_completion
from tooling.procs import free_port, router_process, wait_until

COORDINATOR_WAIT_S = 60.0
"""The coordinator's default ``vlm_timeout_s``: each query's own bound."""
ANSWER = json.dumps(
    {
        "target": "person",
        "found": True,
        "reply": "I have located the person.",
        "objects": [{"bbox_2d": [100, 100, 200, 300], "label": "person"}],
    }
)


class SlowVlmServer:
    """An OpenAI-compatible server that works ``delay_s`` per call, or until its client leaves."""

    def __init__(self, delay_s: float) -> None:
        self.calls = 0
        self.abandoned = 0
        self.busy_s = 0.0
        self._delay_s = delay_s
        self._body = json.dumps(openai_completion(ANSWER)).encode()
        self._lock = threading.Lock()
        # One connection per call, as the figures in the vlm README were measured.
        self._server = FakeVlmServer(self.answer, keep_alive=False, record=False).start()
        self.base_url = self._server.base_url

    def answer(self, call: Call) -> Reply:
        """Work on a chat call for ``delay_s``; drop it if the client leaves first."""
        if call.method != "POST":
            return self._server.canned(call)
        began = time.monotonic()
        left = call.client_gone(self._delay_s)
        with self._lock:
            self.calls += 1
            self.busy_s += time.monotonic() - began
            self.abandoned += left
        return Reply(0, b"") if left else Reply(200, self._body)

    def close(self) -> None:
        self._server.close()


def answer_of(handler: zenoh.Handler[zenoh.Reply]) -> tuple[str, str]:
    """Return (code, text) of a locate's reply: ``ok``, a ServiceError code, or Zenoh's own."""
    for reply in handler:
        if reply.ok is not None:
            return "ok", reply.ok.payload.to_bytes().decode(errors="replace")
        if reply.err is None:
            continue
        raw = reply.err.payload.to_bytes()
        try:
            error = decode(ServiceError, raw).error
        except ValidationError:
            # Not the vlm's: Zenoh's reply when the query's timeout ends it ("Timeout").
            return f"zenoh error {raw.decode(errors='replace')!r}", ""
        return error.code.value, error.message
    return "no reply", ""


def flood(router: str, locates: int) -> None:
    """Send the locates and cancels, wait for every answer and print them."""
    codec = RosCodec()
    frame = codec.encode(
        rgb_image(codec, np.full((480, 640, 3), 90, np.uint8), {"sec": 1, "nanosec": 0}, "cam")
    )
    with open_session(ZenohSettings(connect=[router])) as session:
        bus = ZenohBus(session)
        try:
            wait_until(
                lambda: bool(bus.alive(keys.alive("vlm"), timeout=1.0)),
                timeout=60,
                what="the vlm service",
            )
            prefix = f"flood-{os.getpid()}"
            started = time.monotonic()
            pending = []
            for n in range(locates):
                query = encode(LocateQuery(request_id=f"{prefix}-{n}", text="Reach the person"))
                pending.append(
                    session.get(
                        keys.vlm_locate(),
                        payload=frame,
                        attachment=query,
                        timeout=COORDINATOR_WAIT_S,
                    )
                )
                if n:
                    bus.publish(keys.vlm_cancel(f"{prefix}-{n - 1}"), b"", reliable=True)
            sent_s = time.monotonic() - started
            answers = [answer_of(handler) for handler in pending]
            answered_s = time.monotonic() - started
        finally:
            bus.close()
    codes = Counter(code for code, _ in answers)
    last_code, last_text = answers[-1]
    print(f"{locates} locates sent in {sent_s:.1f} s, each but the last cancelled after it")
    print(f"every answer in {answered_s:.1f} s: {dict(codes)}")
    print(f"the surviving request: {last_code} {last_text[:120]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--locates", type=int, default=1000)
    parser.add_argument("--delay-s", type=float, default=2.0, help="the VLM's time per call")
    args = parser.parse_args()
    vlm_server = SlowVlmServer(args.delay_s)
    try:
        with router_process(free_port()) as router:
            env = {
                **os.environ,
                "LANGNAV_ZENOH_CONNECT": json.dumps([router]),
                "LANGNAV_VLM_BASE_URL": vlm_server.base_url,
                "LANGNAV_VLM_LOG_LEVEL": "WARNING",
            }
            proc = subprocess.Popen([sys.executable, "-m", "vlm"], env=env)
            try:
                flood(router, args.locates)
                time.sleep(1.0)  # the server notices the last abandoned calls
            finally:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=5)
    finally:
        vlm_server.close()
    print(
        f"VLM server: {vlm_server.calls} calls, {vlm_server.abandoned} of them abandoned by the "
        f"proxy, busy {vlm_server.busy_s:.1f} s in all ({args.delay_s:g} s per answered call)"
    )


if __name__ == "__main__":
    main()
