"""``make eval``: the paper's three experiments on the simulator, for both grounding methods.

For every (experiment, method) pair this starts the whole system on that experiment's world
(``tooling.stack``, free loopback ports, simulated time at the given speed), runs the cases file
through the public API exactly as ``langnav eval`` does, writes the JSON/Markdown/PNG reports to
``--out``, and finally rewrites ``docs/results.md`` with our figures beside the paper's.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from evaluator.adapters.gateway import GatewayClient
from evaluator.cases import load_cases
from evaluator.cli import run_cases
from evaluator.core import CaseResult, summarise
from evaluator.report import markdown, plot, report_json
from shared.runtime import interrupt_on_signals
from shared.settings import configure_logging
from shared.zenoh_bus import ZenohBus, open_session
from sim_robot.core.world import load_world
from tooling import access
from tooling.procs import free_port
from tooling.stack import Stack
from tooling.wiring import StackConfig

log = logging.getLogger("langnav.eval")

CASES_DIR = Path(__file__).resolve().parents[1] / "cases"
METHODS = ("paper", "robust")


@dataclass(frozen=True)
class Experiment:
    """One of the paper's experiments: its world and its cases."""

    name: str
    world: str
    cases: Path


EXPERIMENTS = (
    Experiment("exp1", "exp1_bus_stop", CASES_DIR / "exp1.yaml"),
    Experiment("exp2", "exp2_person_mailbox", CASES_DIR / "exp2.yaml"),
    Experiment("exp3", "exp3_kitchen", CASES_DIR / "exp3.yaml"),
)


def run_experiment(
    experiment: Experiment, method: str, out: Path, *, speed: float, timeout: float
) -> list[CaseResult]:
    """Run one experiment with one grounding method on a fresh system; write its reports."""
    cases = load_cases(experiment.cases)
    stack = Stack(
        StackConfig(
            router_port=free_port(),
            gateway_port=free_port(),
            vlm_server_port=free_port(),
            robots=(cases.robot,),
            log_dir=out / "logs" / f"{experiment.name}-{method}",
            env={
                "LANGNAV_SIM_WORLD": experiment.world,
                "LANGNAV_SIM_SPEED": str(speed),
                "LANGNAV_GROUNDING_METHOD": method,
                # Nav2's TurtleBot3 configuration (the paper's) plans with NavFn, tolerance 0.5 m.
                "LANGNAV_SIM_NAV__GOAL_TOLERANCE": "0.5",
            },
        )
    )
    stack.start(timeout=120)
    try:
        client = GatewayClient(stack.config.gateway_url, cases.robot)
        with open_session(stack.session_settings(access.TOOLS)) as session:
            bus = ZenohBus(session)
            try:
                results, _ = run_cases(client, experiment.cases, bus=bus, timeout=timeout)
            finally:
                bus.close()
    finally:
        stack.stop()
    stem = f"{cases.name}-{method}"
    (out / f"{stem}.json").write_text(report_json(cases, results, method))
    (out / f"{stem}.md").write_text(markdown(cases, results, method))
    plot(load_world(experiment.world), cases, results, out / f"{stem}.png")
    return results


RESULTS_HEADER = """# Results: the paper's experiments on our simulator

Written by `make eval` (`python -m evaluator.suite`); do not edit by hand. Every figure below
comes from a run of the whole system — router, six services, simulator — through the public
API, with both grounding methods: `paper` (the published method, exactly) and `robust` (our
default). The paper's own figures sit beside ours in each table.

What differs from the paper's setup:
- The robot, its camera and Nav2 are simulated by `sim_robot` (numpy ray casting with a
  RealSense-like depth noise model, a Nav2-like planner and controller at TurtleBot3 Waffle
  limits, with NavFn's 0.5 m goal tolerance as in Nav2's TurtleBot3 configuration), not Gazebo,
  a TurtleBot3 and a Unitree Go2; Experiment 3 (a real Go2 with a RealSense in the paper) runs in
  the simulated `exp3_kitchen` world.
- The VLM is the simulator's own VLM server: it answers from the rendered frame's ground truth
  and picks the target with a real sentence-embedding model (all-MiniLM-L6-v2), where the paper
  ran Qwen2.5-VL on a GPU. Boxes are therefore tighter than a real VLM's; the grounding error is
  what remains.
- Times are wall-clock times of the whole request (perception and navigation) with simulated
  time at the speed given below; at speed 1 they compare with the paper's directly.
"""


def results_markdown(
    sections: Sequence[tuple[Experiment, str, list[CaseResult]]], speed: float
) -> str:
    """Return docs/results.md: every experiment's table for both methods, and a summary."""
    lines = [RESULTS_HEADER, f"Simulated time ran at speed {speed:g}.", ""]
    lines += [
        "## Summary",
        "",
        "| experiment | method | succeeded | mean error (m) | paper mean error (m) "
        "| mean goal vs ideal (m) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for experiment, method, results in sections:
        ours = summarise(results)
        cases = load_cases(experiment.cases)
        paper = [c.paper.error_m for c in cases.cases if c.paper and c.paper.error_m is not None]
        paper_mean = f"{sum(paper) / len(paper):.3f}" if paper else "–"
        mean = "–" if ours.mean_error_m is None else f"{ours.mean_error_m:.3f}"
        ideal = "–" if ours.mean_goal_error_m is None else f"{ours.mean_goal_error_m:.3f}"
        lines.append(
            f"| {experiment.name} | `{method}` | {ours.succeeded}/{ours.cases} | {mean} | "
            f"{paper_mean} | {ideal} |"
        )
    lines.append("")
    for experiment, method, results in sections:
        cases = load_cases(experiment.cases)
        lines += [f"## {cases.description or experiment.name}", ""]
        lines.append(markdown(cases, results, method))
        lines.append(f"![{experiment.name} {method}](eval/{cases.name}-{method}.png)")
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """Run every experiment with both methods and rewrite docs/results.md."""
    parser = argparse.ArgumentParser(prog="python -m evaluator.suite", description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("docs/eval"))
    parser.add_argument("--results", type=Path, default=Path("docs/results.md"))
    parser.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second")
    parser.add_argument("--timeout", type=float, default=240.0, help="seconds per case")
    parser.add_argument("--only", action="append", help="experiment name(s) to run")
    args = parser.parse_args(argv)
    configure_logging("INFO")
    interrupt_on_signals()  # each experiment's stack stops on the way out
    args.out.mkdir(parents=True, exist_ok=True)
    chosen = [e for e in EXPERIMENTS if not args.only or e.name in args.only]
    sections = []
    try:
        for experiment in chosen:
            for method in METHODS:
                log.info("running %s with grounding %s", experiment.name, method)
                results = run_experiment(
                    experiment, method, args.out, speed=args.speed, timeout=args.timeout
                )
                sections.append((experiment, method, results))
    except KeyboardInterrupt:
        log.error("interrupted; %s left as it was", args.results)
        raise SystemExit(130) from None
    args.results.write_text(results_markdown(sections, args.speed))
    log.info("wrote %s", args.results)


if __name__ == "__main__":
    main()
