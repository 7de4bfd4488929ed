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
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import zenoh
from pydantic import ValidationError

from shared import keys
from shared.messages import LocateQuery, ServiceError, decode, encode
from shared.ros.codec import RosCodec
from shared.ros.images import rgb_image
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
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
        self._lock = threading.Lock()
        body = json.dumps(
            {
                "id": "chatcmpl-bench",
                "object": "chat.completion",
                "created": 0,
                "model": "qwen2.5-vl-7b-instruct",
                "choices": [
                    {
                        "index": 0,
                        "finish_reason": "stop",
                        "message": {"role": "assistant", "content": ANSWER},
                    }
                ],
            }
        ).encode()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: object) -> None:
                pass

            def do_POST(self) -> None:
                self.rfile.read(int(self.headers.get("Content-Length", "0")))
                began = time.monotonic()
                left = server.work(self.connection, began + delay_s)
                with server._lock:
                    server.calls += 1
                    server.busy_s += time.monotonic() - began
                    server.abandoned += left
                if left:
                    return
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

        self._http = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._http.daemon_threads = True
        self.base_url = f"http://127.0.0.1:{self._http.server_address[1]}/v1"
        self._thread = threading.Thread(target=self._http.serve_forever, daemon=True)
        self._thread.start()

    @staticmethod
    def work(conn: socket.socket, until: float) -> bool:
        """Wait until ``until``; return True as soon as the client closes the connection."""
        while (left := until - time.monotonic()) > 0:
            readable, _, _ = select.select([conn], [], [], left)
            if readable and conn.recv(1, socket.MSG_PEEK) == b"":
                return True
        return False

    def close(self) -> None:
        self._http.shutdown()
        self._http.server_close()
        self._thread.join(timeout=5)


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
