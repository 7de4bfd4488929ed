"""``langnav eval``: run a cases file against a running system, write the reports.

The harness talks to the system only through its public API (the gateway's websocket chat and
REST status), so it measures a simulated or a real deployment alike. On the simulator it also
places the robot at each case's start pose through the simulator's own Zenoh key; against a
real robot use ``--no-place`` and put the robot there yourself (the report records the pose the
robot actually started from).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path

from evaluator.adapters.gateway import GatewayClient, GatewayError
from evaluator.adapters.sim import place_robot
from evaluator.cases import CaseFileError, load_cases
from evaluator.core import CaseResult, score
from evaluator.report import markdown, plot, report_json
from shared.bus import Bus, BusError
from shared.messages import Pose2D
from shared.runtime import interrupt_on_signals
from shared.settings import ZenohSettings, configure_logging
from tooling.procs import wait_until

log = logging.getLogger("langnav.eval")


def _settled(client: GatewayClient, target: Pose2D) -> bool:
    pose = client.pose()
    return (
        pose is not None
        and math.hypot(pose.x - target.x, pose.y - target.y) < 0.02
        and abs(math.remainder(pose.yaw - target.yaw, math.tau)) < 0.02
    )


def run_cases(
    client: GatewayClient,
    cases_path: Path,
    *,
    bus: Bus | None,
    timeout: float,
) -> tuple[list[CaseResult], float]:
    """Run every case in order; return the results and the wall time the run took."""
    cases = load_cases(cases_path)
    results = []
    started = time.monotonic()
    for case in cases.cases:
        start = Pose2D(x=case.start.x, y=case.start.y, yaw=case.start.yaw)
        if bus is not None:
            place_robot(bus, cases.robot, start)
            # The next frame must be taken from the new pose before we ask.
            wait_until(partial(_settled, client, start), timeout=10, what="the robot to settle")
            time.sleep(0.5)  # one frame period at the simulator's default 5 Hz, and margin
        log.info("%s: %s", case.id, case.prompt)
        try:
            run = client.request(
                case.prompt, navigate=case.navigate, timeout=timeout, then=case.then
            )
            result = score(case, run.events, elapsed_s=run.elapsed_s)
        except GatewayError as exc:
            result = score(case, [], elapsed_s=timeout).model_copy(update={"failure": str(exc)})
        log.info("%s: %s, error %s m", case.id, result.outcome.value, _fmt(result.error_m))
        results.append(result)
    return results, time.monotonic() - started


def _fmt(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point of the ``langnav`` command."""
    parser = argparse.ArgumentParser(prog="langnav", description="langnav tools")
    sub = parser.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("eval", help="run evaluation cases against a running system")
    ev.add_argument("--world", type=Path, required=True, help="world file (for the map plot)")
    ev.add_argument("--cases", type=Path, required=True, help="cases file (YAML)")
    ev.add_argument("--out", type=Path, required=True, help="folder for the reports")
    ev.add_argument("--gateway", default="http://127.0.0.1:8000", help="gateway base URL")
    ev.add_argument("--api-key", default=None, help="gateway API key, if it needs one")
    ev.add_argument(
        "--zenoh", default="tcp/127.0.0.1:7447", help="router endpoint (to place the sim robot)"
    )
    ev.add_argument(
        "--no-place", action="store_true", help="do not teleport the robot (a real robot)"
    )
    ev.add_argument("--label", default="default", help="names the run (e.g. the grounding method)")
    ev.add_argument("--timeout", type=float, default=180.0, help="seconds per case")
    args = parser.parse_args(argv)
    configure_logging("INFO")
    interrupt_on_signals()

    from sim_robot.core.world import WorldError, load_world

    try:
        cases = load_cases(args.cases)
        world = load_world(str(args.world))
    except (CaseFileError, WorldError) as exc:
        log.error("%s", exc)
        raise SystemExit(2) from None
    client = GatewayClient(args.gateway, cases.robot, api_key=args.api_key)
    try:
        if args.no_place:
            results, wall = run_cases(client, args.cases, bus=None, timeout=args.timeout)
        else:
            from shared.zenoh_bus import ZenohBus, open_session

            with open_session(ZenohSettings(connect=[args.zenoh])) as session:
                bus = ZenohBus(session)
                try:
                    results, wall = run_cases(client, args.cases, bus=bus, timeout=args.timeout)
                finally:
                    bus.close()
    except (GatewayError, BusError, TimeoutError) as exc:
        log.error("evaluation stopped: %s", exc)
        raise SystemExit(1) from None
    except KeyboardInterrupt:
        log.error("interrupted; no report written")
        raise SystemExit(130) from None
    args.out.mkdir(parents=True, exist_ok=True)
    stem = f"{cases.name}-{args.label}"
    (args.out / f"{stem}.json").write_text(report_json(cases, results, args.label))
    (args.out / f"{stem}.md").write_text(markdown(cases, results, args.label))
    plot(world, cases, results, args.out / f"{stem}.png")
    log.info("%s: %d cases in %.0f s; reports in %s", cases.name, len(results), wall, args.out)
    sys.stdout.write(markdown(cases, results, args.label) + "\n")


if __name__ == "__main__":
    main()
