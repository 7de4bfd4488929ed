"""Run the simulator: ``python -m sim_robot`` (or ``langnav-sim-robot``)."""

# ruff: noqa: E402 - the BLAS setting below must come before numpy is first imported
from __future__ import annotations

import logging
import os

# One OpenBLAS thread (unless set otherwise), read when numpy loads it: the simulator's products
# are small (the VLM server's sentence embedder), and on a loaded machine each threaded
# product waited for its threads to get a core: the embedder's warm-up took 50-64 s instead
# of 2-3 s, and the first request outlived the vlm proxy's 30 s.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from shared.runtime import run_service
from shared.settings import configure_logging, load_settings
from sim_robot.adapters.simulator import Simulator
from sim_robot.config import SimSettings
from sim_robot.core.world import WorldError, load_world

log = logging.getLogger("sim_robot")

# Every get_result query holds a bus worker until its goal ends.
BUS_WORKERS = 64


def main() -> None:
    """Run the simulated robots and VLM server until SIGINT/SIGTERM."""
    settings = load_settings(SimSettings, "langnav-sim-robot")
    configure_logging(settings.log_level)
    try:
        world = load_world(settings.world)
    except WorldError as exc:
        raise SystemExit(f"langnav-sim-robot: {exc}") from None
    run_service(settings.zenoh, lambda bus: Simulator(bus, world, settings), workers=BUS_WORKERS)
    log.info("simulator stopped")


if __name__ == "__main__":
    main()
