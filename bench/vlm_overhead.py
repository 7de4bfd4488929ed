"""Measure the vlm proxy's own cost per locate call on a 640×480 frame, the server's time excluded.

Two figures, p50 and p95 over N calls after a warm-up:
  * pipeline: encode the frame (JPEG, base64), build the prompt and request body and serialize
    it, then decode the server's response JSON, parse the answer and map its boxes — the pure
    work of ``vlm.core.prepare_call`` + ``finish_call``, per backend and box convention;
  * client: a whole ``VlmClient.locate`` against a loopback HTTP server (``tooling.fake_vlm``)
    that answers a canned body at once, minus the server's own time on each request — the
    pipeline plus HTTP on loopback.

The frame is a camera-like scene (shaded wall and floor, coloured objects, sensor noise); JPEG
cost depends on content, so a worst case (uniform random noise) is printed too.
Target (issue 4): ≤ 10 ms p95.

Run: ``.venv/bin/python bench/vlm_overhead.py [--calls N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable

import numpy as np

from shared.boxes import BoxConvention
from tooling.fake_vlm import FakeVlmServer, ollama_chat, openai_completion
from tooling.procs import wait_until
from vlm.adapters.vlm_client import VlmClient
from vlm.config import VlmSettings
from vlm.core import finish_call, prepare_call

WIDTH, HEIGHT = 640, 480
TARGET_P95_MS = 10.0


def camera_like_frame(seed: int = 0) -> np.ndarray:
    """Return a 640×480 RGB frame with the statistics of a rendered indoor scene."""
    rng = np.random.default_rng(seed)
    rows = np.linspace(0.0, 1.0, HEIGHT)[:, None, None]
    cols = np.linspace(0.0, 1.0, WIDTH)[None, :, None]
    wall = np.array([190.0, 185.0, 170.0]) * (0.8 + 0.2 * cols) * np.ones((HEIGHT, WIDTH, 1))
    floor = np.array([120.0, 100.0, 80.0]) * (0.6 + 0.4 * rows) * np.ones((HEIGHT, WIDTH, 1))
    img = np.where(rows > 0.55, floor, wall)
    for x0, y0, w, h, colour in (
        (100, 150, 80, 270, (200, 60, 50)),
        (420, 250, 85, 150, (40, 70, 190)),
        (260, 300, 120, 90, (90, 140, 70)),
    ):
        shade = np.linspace(1.0, 0.7, w)[None, :, None]
        img[y0 : y0 + h, x0 : x0 + w] = np.array(colour) * shade
    img += rng.normal(0.0, 2.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def answer_for(convention: BoxConvention) -> str:
    """Return a typical answer (two boxes) in the convention's key and numbers."""
    boxes: dict[BoxConvention, list[list[float]]] = {
        BoxConvention.QWEN25: [[101, 149, 181, 417], [423, 251, 507, 397]],
        BoxConvention.QWEN3: [[158, 312, 283, 869], [656, 521, 786, 833]],
        BoxConvention.GEMINI: [[312, 158, 869, 283], [521, 656, 833, 786]],
        BoxConvention.NORMALIZED: [[0.158, 0.312, 0.283, 0.869], [0.656, 0.521, 0.786, 0.833]],
        BoxConvention.PIXELS: [[101, 150, 181, 417], [420, 250, 503, 400]],
    }
    box = boxes[convention]
    return json.dumps(
        {
            "target": "person",
            "found": True,
            "reply": "I have located the person.",
            "objects": [{convention.key: b, "label": "person"} for b in box],
        }
    )


def response_bytes(settings: VlmSettings) -> bytes:
    """Return the raw response body the server would send for ``settings``' backend."""
    content = "```json\n" + answer_for(settings.effective_convention) + "\n```"
    shape = ollama_chat if settings.backend == "ollama" else openai_completion
    return json.dumps(shape(content, model=settings.model)).encode()


def percentiles(samples: list[float]) -> tuple[float, float]:
    """Return (p50, p95) of ``samples`` in milliseconds."""
    ordered = sorted(samples)
    p95 = ordered[min(len(ordered) - 1, round(0.95 * (len(ordered) - 1)))]
    return statistics.median(ordered) * 1e3, p95 * 1e3


Figures = tuple[float, float, float, float]
"""Wall-clock p50, p95, then this thread's CPU time p50, p95, in ms."""


def timed(call: Callable[[], object], calls: int, warmup: int = 10) -> Figures:
    """Time ``call`` ``calls`` times after a warm-up, on the wall clock and in CPU time."""
    for _ in range(warmup):
        call()
    wall, cpu = [], []
    for _ in range(calls):
        start, start_cpu = time.perf_counter(), time.thread_time()
        call()
        wall.append(time.perf_counter() - start)
        cpu.append(time.thread_time() - start_cpu)
    return (*percentiles(wall), *percentiles(cpu))


def bench_pipeline(settings: VlmSettings, frame: np.ndarray, calls: int) -> Figures:
    """Time prepare_call + response decoding + finish_call, no I/O."""
    config = settings.call_config()
    raw = response_bytes(settings)

    def once() -> None:
        call = prepare_call(config, frame, "I need to send a letter")
        result = finish_call(config, call, json.loads(raw), 0.0)
        assert result.found and len(result.detections) == 2

    return timed(once, calls)


def bench_client(settings: VlmSettings, frame: np.ndarray, calls: int) -> tuple[float, float]:
    """Time whole locate calls over loopback, minus the server handler's own time."""
    server = FakeVlmServer(record=False, model=settings.model).start()
    server.raw_body = response_bytes(settings)
    base = server.root_url if settings.backend == "ollama" else server.base_url
    live = settings.model_copy(update={"base_url": base})
    try:
        with VlmClient(live) as client:
            for _ in range(10):
                client.locate(frame, "I need to send a letter")
            server.handler_s.clear()
            samples = []
            for _ in range(calls):
                start = time.perf_counter()
                client.locate(frame, "I need to send a letter")
                samples.append(time.perf_counter() - start)
            # The server notes a call's time after writing its answer: the client may have
            # read it (and returned) before the last note is in.
            wait_until(lambda: len(server.handler_s) >= calls, timeout=5.0, what="the server")
            handler = server.handler_s[-calls:]
    finally:
        server.close()
    return percentiles([total - own for total, own in zip(samples, handler, strict=True)])


def main() -> None:
    """Print p50/p95 of the proxy's overhead per backend and convention."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=200)
    args = parser.parse_args()
    scene = camera_like_frame()
    noise = np.random.default_rng(1).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    cases = [
        ("openai / qwen2.5", VlmSettings()),
        ("vllm / qwen3", VlmSettings(backend="vllm", model="Qwen/Qwen3-VL-8B-Instruct")),
        ("openai / gemini", VlmSettings(model="gemini-2.5-flash")),
        ("llamacpp / normalized", VlmSettings(backend="llamacpp", model="gpt-4o")),
        ("ollama / qwen2.5", VlmSettings(backend="ollama", model="qwen2.5vl:7b")),
    ]
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    print(
        f"vlm proxy overhead on a {WIDTH}x{HEIGHT} frame, {args.calls} calls, ms p50 / p95 "
        f"(load average {load} on {os.cpu_count()} CPUs: wall-clock p95 includes waiting for "
        "a CPU; CPU time does not)"
    )
    print(
        f"  {'backend / convention':24s} {'pipeline wall':>15s} {'pipeline CPU':>15s} "
        f"{'client+loopback':>17s}"
    )
    worst_wall = worst_cpu = 0.0
    for name, settings in cases:
        p50, p95, c50, c95 = bench_pipeline(settings, scene, args.calls)
        h50, h95 = bench_client(settings, scene, args.calls)
        worst_wall, worst_cpu = max(worst_wall, p95, h95), max(worst_cpu, c95)
        print(
            f"  {name:24s} {p50:6.2f} / {p95:6.2f} {c50:6.2f} / {c95:6.2f} {h50:7.2f} / {h95:6.2f}"
        )
    for label, settings, frame in (
        ("JPEG of random noise (worst case)", VlmSettings(), noise),
        ("PNG instead of JPEG (lossless)", VlmSettings(image_format="png"), scene),
    ):
        p50, p95, c50, c95 = bench_pipeline(settings, frame, args.calls)
        print(f"  {label:40s} wall {p50:6.2f} / {p95:6.2f}  CPU {c50:6.2f} / {c95:6.2f}")
    for what, worst in (("wall-clock", worst_wall), ("CPU", worst_cpu)):
        verdict = "meets" if worst <= TARGET_P95_MS else "MISSES"
        print(
            f"camera-like frames, worst {what} p95 {worst:.2f} ms: {verdict} the "
            f"{TARGET_P95_MS:g} ms target"
        )


if __name__ == "__main__":
    main()
