"""The chat page's camera view: bytes a second per watching page, and the gateway's CPU for it.

The whole system runs on the simulator (its camera at 5 frames a second, 640×480). A "page" is
a client that does what ``static/view.js`` does: ask for ``camera.jpg?width=W`` with the ETag of
the frame it has (``If-None-Match``: an unchanged frame is a bodiless 304), wait 300 ms after
each answer, and ask for the ``scene`` every 500 ms. The gateway's CPU is read from ``/proc``
over each window: first with no page (the gateway is not subscribed to the camera at all),
then with 1 and 3 pages watching.

Run: ``.venv/bin/python bench/camera_feed.py [--seconds 20] [--width 480]``.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time
import urllib.error
import urllib.request

from _common import cpu_seconds, header, run_main, running_stack

CAMERA_PERIOD_S = 0.3
SCENE_PERIOD_S = 0.5


class Page:
    """One watching page: polls the camera and the scene on threads of its own."""

    def __init__(self, base: str, robot: str, width: int) -> None:
        self._camera = f"{base}/api/v1/robots/{robot}/camera.jpg?width={width}"
        self._scene = f"{base}/api/v1/robots/{robot}/scene"
        self.bytes = 0
        self.frames = 0
        self.unchanged = 0
        self.sizes: list[int] = []
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._poll_camera, daemon=True),
            threading.Thread(target=self._poll_scene, daemon=True),
        ]

    def start(self) -> None:
        for thread in self._threads:
            thread.start()

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(10)

    def _poll_camera(self) -> None:
        tag = ""
        while not self._stop.is_set():
            request = urllib.request.Request(self._camera, headers={"If-None-Match": tag})
            try:
                with urllib.request.urlopen(request, timeout=10) as response:
                    body = response.read()
                    tag = response.headers.get("ETag", "")
                    self.frames += 1
                    self.sizes.append(len(body))
                    self.bytes += len(body) + len(str(response.headers))
            except urllib.error.HTTPError as exc:
                if exc.code != 304:
                    raise
                self.unchanged += 1
                self.bytes += len(str(exc.headers))
            self._stop.wait(CAMERA_PERIOD_S)

    def _poll_scene(self) -> None:
        while not self._stop.is_set():
            with urllib.request.urlopen(self._scene, timeout=10) as response:
                self.bytes += len(response.read()) + len(str(response.headers))
            self._stop.wait(SCENE_PERIOD_S)


def window(gateway_pid: int, pages: list[Page], seconds: float) -> tuple[float, float]:
    """Run ``pages`` for ``seconds``; return the gateway's CPU share and the wall time."""
    for page in pages:
        page.start()
    time.sleep(1.0)  # the first requests subscribe: not part of the steady state
    for page in pages:
        page.bytes = page.frames = page.unchanged = 0
        page.sizes.clear()
    cpu0, wall0 = cpu_seconds(gateway_pid), time.monotonic()
    time.sleep(seconds)
    cpu, wall = cpu_seconds(gateway_pid) - cpu0, time.monotonic() - wall0
    for page in pages:
        page.stop()
    return cpu / wall, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each window")
    parser.add_argument("--width", type=int, default=480, help="camera.jpg's width")
    args = parser.parse_args()
    header(
        "camera feed of the chat page",
        f"simulator camera 5 fps 640x480; page asks camera.jpg?width={args.width} every "
        f"{CAMERA_PERIOD_S * 1000:.0f} ms after each answer (ETag), scene every "
        f"{SCENE_PERIOD_S * 1000:.0f} ms; {args.seconds:g} s windows",
    )
    with running_stack() as stack:
        base = stack.config.gateway_url
        pid = stack.processes["gateway"].pid
        idle, _ = window(pid, [], args.seconds)
        print(f"no page:  gateway CPU {idle * 100:.1f}% of one core")
        for count in (1, 3):
            pages = [Page(base, "bot1", args.width) for _ in range(count)]
            share, wall = window(pid, pages, args.seconds)
            sizes = [s for p in pages for s in p.sizes]
            per_page = statistics.mean(p.bytes / wall for p in pages)
            fps = statistics.mean(p.frames / wall for p in pages)
            unchanged = statistics.mean(p.unchanged / wall for p in pages)
            print(
                f"{count} page{'s' if count > 1 else ' '}: {per_page / 1024:.1f} KiB/s per page "
                f"({fps:.2f} frames/s, {unchanged:.2f} unchanged/s, JPEG median "
                f"{statistics.median(sizes) / 1024:.1f} KiB); gateway CPU {share * 100:.1f}% "
                f"of one core (+{(share - idle) * 100:.1f}% over no page)"
            )


if __name__ == "__main__":
    run_main(main)
