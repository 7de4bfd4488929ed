"""What a second router costs a request: the vlm/locate round trip through one router or two.

A site meshes a robot's own router, or a GPU host's, with the edge box's (docs/deploy.md, "A site
with many robots"). This measures the query the coordinator sends the vlm for every request,
with the payload it carries (one 640x480 rgb8 ``sensor_msgs/Image``, 0.9 MB, or a 60 kB JPEG
when the robot's colour is compressed; 100 bytes for the routers' cost alone) and a small
reply, interleaved in two deployments: the vlm on the edge box's router, and the vlm behind a
second router meshed with it. Both routers run the configuration ``tooling.access`` writes
(authentication, deny-by-default access control); zenohd when LANGNAV_ZENOHD names it (``make
zenohd``), else the Python router (the same engine). All on loopback: this is the routers' own
cost, not a network's.

Run: ``.venv/bin/python bench/router_hop.py [--queries 200]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from time import perf_counter

from _common import header, run_main, summary

from shared import keys
from shared.bus import Query
from shared.settings import RobotConfig, ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from tooling import access
from tooling.procs import free_port, port_open, wait_until

PAYLOADS = {
    "raw 640x480 rgb8 (0.9 MB)": 640 * 480 * 3 + 54,
    "JPEG (60 kB)": 60_000,
    "no image (100 B)": 100,
}
"""Bytes of a locate query: the image's CDR (header and fields about 54 bytes more)."""


@contextmanager
def router(config: Path, port: int) -> Iterator[None]:
    """Run zenohd (LANGNAV_ZENOHD) or the Python router on ``config`` until the block ends."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("LANGNAV_")}
    zenohd = os.environ.get("LANGNAV_ZENOHD", "")
    if zenohd and Path(zenohd).is_file():
        command = [zenohd, "-c", str(config)]
    else:
        command = [sys.executable, "-m", "tooling.router"]
        env |= {
            "LANGNAV_ROUTER_CONFIG": str(config),
            "LANGNAV_ROUTER_LISTEN": json.dumps([f"tcp/127.0.0.1:{port}"]),
        }
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: port_open(port), timeout=15, what=f"the router ({command[0]})")
        yield
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def bus(folder: Path, identity: str, port: int, stack: ExitStack) -> ZenohBus:
    """Open ``identity``'s session on the router at ``port``; closed with ``stack``."""
    settings = ZenohSettings(
        connect=[f"tcp/127.0.0.1:{port}"],
        user=identity,
        password_file=access.password_file(folder, identity),
    )
    session = stack.enter_context(open_session(settings))
    opened = ZenohBus(session)
    stack.callback(opened.close)
    return opened


def deployment(folder: Path, *, meshed: bool, stack: ExitStack) -> ZenohBus:
    """Start a deployment whose vlm is behind a second router (or not); return the coordinator's
    bus once the vlm's locate queryable answers it."""
    edge_port, second_port = free_port(), free_port()
    edge = f"tcp/127.0.0.1:{edge_port}"
    second = access.MeshedRouter(
        name="gpu",
        identities=(access.VLM,),
        listen=(f"tcp/127.0.0.1:{second_port}",),
        connect=(edge,),
    )
    config = access.write_deployment(
        folder,
        [RobotConfig(name="bot1")],
        simulator=False,
        listen=[edge],
        meshed=[second] if meshed else [],
    )
    stack.enter_context(router(config, edge_port))
    if meshed:
        stack.enter_context(router(access.meshed_file(folder, "gpu"), second_port))
    vlm = bus(folder, access.VLM, second_port if meshed else edge_port, stack)
    coordinator = bus(folder, access.COORDINATOR, edge_port, stack)

    def answer(query: Query) -> None:
        query.reply(b'{"found": true}')

    stack.callback(vlm.serve(keys.vlm_locate(), answer).close)
    wait_until(
        lambda: any(r.ok for r in coordinator.query(keys.vlm_locate(), b"", timeout=1.0)),
        timeout=15,
        what="the vlm's queryable through the routers",
    )
    return coordinator


def round_trip(coordinator: ZenohBus, payload: bytes) -> float:
    """Return one locate query's round trip (s)."""
    start = perf_counter()
    replies = coordinator.query(keys.vlm_locate(), payload, timeout=5.0)
    if not any(r.ok for r in replies):
        raise RuntimeError("a locate query got no answer")
    return perf_counter() - start


def main() -> None:
    """Print the locate round trip through one router and through two."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--queries", type=int, default=200)
    args = parser.parse_args()
    zenohd = os.environ.get("LANGNAV_ZENOHD", "")
    which = "zenohd" if zenohd and Path(zenohd).is_file() else "the Python router"
    header(
        "router_hop: the vlm/locate round trip, the vlm on the edge router or behind a second",
        f"{args.queries} queries per payload, one at a time, loopback, {which}, ACL on",
    )
    with tempfile.TemporaryDirectory(prefix="langnav-hop-") as tmp, ExitStack() as stack:
        one = deployment(Path(tmp) / "one", meshed=False, stack=stack)
        two = deployment(Path(tmp) / "two", meshed=True, stack=stack)
        for label, size in PAYLOADS.items():
            payload = bytes(size)
            times: dict[ZenohBus, list[float]] = {one: [], two: []}
            for _ in range(args.queries):  # interleaved: both see the same machine load
                for coordinator, measured in times.items():
                    measured.append(round_trip(coordinator, payload))
            print(summary(f"one router, {label}", times[one]))
            print(summary(f"two routers, {label}", times[two]))


if __name__ == "__main__":
    run_main(main)
