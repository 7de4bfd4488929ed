"""Frame transport through the router: 640x480 RGB + depth at 30 Hz, latency and drops.

A Python Zenoh router runs as a subprocess; this script starts a second copy of itself as the
publisher (one session, in its own process like the simulator) and subscribes in its own
session through ``ZenohBus``, the way the coordinator receives frames. Each frame is a
``sensor_msgs/Image`` CDR built with ``shared.ros`` (rgb8, and 16UC1 depth with the same header
stamp) on the bridge keys of robot ``bot1``; the attachment carries a sequence number and the
wall-clock time just before ``put``. Latency is put -> subscriber callback (same host clock).

Run: ``.venv/bin/python bench/frame_transport.py [--duration 20] [--rate 30]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from _common import header, run_main, summary, verdict

from shared import keys
from shared.bus import Sample
from shared.ros.codec import IMAGE, RosCodec
from shared.ros.convert import now_stamp
from shared.ros.images import depth_image, rgb_image
from shared.settings import RobotTopics, ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from tooling.procs import free_port, router_process

WIDTH, HEIGHT = 640, 480
OPTICAL_FRAME = "camera_color_optical_frame"
COLOR_KEY = keys.ros_key("bot1", RobotTopics().color_image)
DEPTH_KEY = keys.ros_key("bot1", RobotTopics().depth_image)
STAMP = struct.Struct("<qq")
"""Attachment: sequence number (negative while warming up), wall-clock ns just before put."""
TARGET_P99_MS = 10.0


# ---------------------------------------------------------------- publisher process


def publish(endpoint: str, rate: float, duration: float, warmup: float) -> None:
    """Publish RGB + depth pairs at ``rate``; print a JSON summary line at the end."""
    codec = RosCodec()
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH]
    rgb = np.stack([cols % 256, rows % 256, (rows + cols) % 256], axis=-1).astype(np.uint8)
    depth_m = (0.5 + (rows + cols) / (HEIGHT + WIDTH) * 4.0).astype(np.float32)
    count, warm = round(rate * duration), round(rate * warmup)
    period = 1.0 / rate
    build_s: list[float] = []
    late = 0
    with open_session(ZenohSettings(connect=[endpoint])) as session:
        bus = ZenohBus(session)
        try:
            start = time.monotonic()
            for i in range(-warm, count):
                next_at = start + (i + warm) * period
                delay = next_at - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -period:
                    late += 1  # a whole period behind schedule: the publisher is starved
                t0 = time.perf_counter()
                stamp = now_stamp()
                color = codec.encode(rgb_image(codec, rgb, stamp, OPTICAL_FRAME))
                depth = codec.encode(depth_image(codec, depth_m, stamp, OPTICAL_FRAME, "16UC1"))
                build_s.append(time.perf_counter() - t0)
                bus.publish(COLOR_KEY, color, attachment=STAMP.pack(i, time.time_ns()))
                bus.publish(DEPTH_KEY, depth, attachment=STAMP.pack(i, time.time_ns()))
            elapsed = time.monotonic() - start
        finally:
            bus.close()
    result = {
        "sent": count,
        "rate_hz": (count + warm) / elapsed,
        "late": late,
        "build_ms": statistics.median(build_s) * 1000.0,
        "color_bytes": len(color),
        "depth_bytes": len(depth),
    }
    print(json.dumps(result), flush=True)


# ---------------------------------------------------------------- subscriber (this process)


@dataclass
class Stream:
    """What arrived on one key."""

    latencies: dict[int, float] = field(default_factory=dict)
    duplicates: int = 0
    out_of_order: int = 0
    last_seq: int = -1
    last_payload: bytes = b""


class Recorder:
    """Subscriber callbacks: record each frame's latency by sequence number."""

    def __init__(self) -> None:
        self.streams = {COLOR_KEY: Stream(), DEPTH_KEY: Stream()}
        self._lock = threading.Lock()

    def on_sample(self, sample: Sample) -> None:
        """Record one frame (warm-up frames are ignored)."""
        received = time.time_ns()
        if sample.attachment is None:
            return
        seq, sent = STAMP.unpack(sample.attachment)
        if seq < 0:
            return
        with self._lock:
            stream = self.streams[sample.key]
            if seq in stream.latencies:
                stream.duplicates += 1
            stream.latencies[seq] = (received - sent) / 1e9
            if seq < stream.last_seq:
                stream.out_of_order += 1
            stream.last_seq = max(stream.last_seq, seq)
            stream.last_payload = sample.payload

    def complete(self, count: int) -> bool:
        """Whether every frame arrived on every stream."""
        with self._lock:
            return all(len(s.latencies) >= count for s in self.streams.values())


def run(duration: float, rate: float, warmup: float) -> None:
    """Run router, publisher and subscriber; print latency percentiles and drops."""
    count = round(rate * duration)
    header(
        "frame transport through the router: 640x480 RGB + depth",
        f"{rate:g} Hz for {duration:g} s ({count} pairs, after {warmup:g} s warm-up): one",
        "publisher process, one subscriber session (ZenohBus), Python router in between.",
        "Latency: put -> subscriber callback. Target: p99 <= 10 ms, no drops.",
    )
    recorder = Recorder()
    os.environ.setdefault("LANGNAV_ROUTER_LOG_LEVEL", "WARNING")  # the router's start/stop lines
    with router_process(free_port()) as endpoint:
        with open_session(ZenohSettings(connect=[endpoint])) as session:
            bus = ZenohBus(session)
            handles = [bus.subscribe(k, recorder.on_sample) for k in (COLOR_KEY, DEPTH_KEY)]
            command = [sys.executable, __file__, "--publish", endpoint]
            command += ["--rate", str(rate), "--duration", str(duration), "--warmup", str(warmup)]
            publisher = subprocess.Popen(command, stdout=subprocess.PIPE)
            try:
                out, _ = publisher.communicate(timeout=duration + warmup + 60)
            finally:
                if publisher.poll() is None:
                    publisher.terminate()
                    publisher.wait(timeout=10)
            if publisher.returncode != 0:
                raise SystemExit(f"the publisher exited with code {publisher.returncode}")
            sent = json.loads(out.decode().strip().splitlines()[-1])
            # Frames still in flight when the publisher exits: wait a little for them.
            deadline = time.monotonic() + 2.0
            while not recorder.complete(count) and time.monotonic() < deadline:
                time.sleep(0.05)
            for handle in handles:
                handle.close()
            bus.close()
    report(recorder, sent, count)


def report(recorder: Recorder, sent: dict[str, float], count: int) -> None:
    """Print the figures of one run."""
    print(
        f"   publisher: {sent['rate_hz']:.2f} Hz achieved, {sent['late']:g} frames behind "
        f"schedule, building both CDR images took {sent['build_ms']:.2f} ms (median); "
        f"payloads {sent['color_bytes'] / 1e6:.2f} MB + {sent['depth_bytes'] / 1e6:.2f} MB"
    )
    codec = RosCodec()
    every: list[float] = []
    drops_total = 0
    for key, stream in recorder.streams.items():
        drops = count - len(stream.latencies)
        drops_total += drops
        every.extend(stream.latencies.values())
        image = codec.decode(stream.last_payload, IMAGE) if stream.last_payload else None
        shape = f"{image.width}x{image.height} {image.encoding}" if image is not None else "none"
        print(summary(key, list(stream.latencies.values()), target_ms=TARGET_P99_MS, target_q=99))
        print(
            f"   {'':<43} drops {drops}, duplicates {stream.duplicates}, "
            f"out of order {stream.out_of_order}, last payload decodes as {shape}"
        )
    rate = drops_total / (2 * count) if count else math.nan
    print(summary("both streams", every, target_ms=TARGET_P99_MS, target_q=99))
    print(f"drops: {drops_total} of {2 * count} ({rate:.2%})  no drops: {verdict(not drops_total)}")


def main() -> None:
    """Run the benchmark, or (``--publish``) be its publisher process."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--warmup", type=float, default=2.0)
    parser.add_argument("--publish", metavar="ENDPOINT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish:
        publish(args.publish, args.rate, args.duration, args.warmup)
    else:
        run(args.duration, args.rate, args.warmup)


if __name__ == "__main__":
    run_main(main)
