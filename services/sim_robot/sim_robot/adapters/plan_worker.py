"""A robot's planner server: paths computed on a thread of their own, off the motion thread.

Nav2 runs its planner server apart from its controller: while a path is computed the robot
keeps localising and publishing TF. Here the robot's motion thread keeps stepping the
:class:`NavCore` (which holds the robot still while it waits), publishing /tf, its state,
feedback and status, and tells the worker each tick which plan the core awaits
(:meth:`PlanWorker.want`). The worker computes it and hands the outcome to ``deliver``; a plan
the core no longer awaits (its goal was canceled, preempted or ended) is abandoned mid-search
through the planner's cancel checker, or never started if it was still queued.

One worker per robot, as each Nav2 robot has its own planner server: a long plan of one robot
never queues another robot's short one. A thread, not a process: the planner reads the
robot's cost grid in place (a process would need its own copy of a 1.3 M-cell grid and of the
obstacles per plan), and a search yields the GIL to the motion threads at the interpreter's
switch interval (5 ms): /tf stays within tens of ms of its beat.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from shared.ros.codes import Nav2Error
from sim_robot.adapters.priority import lower_this_thread
from sim_robot.core.goals import PlanOutcome, PlanRequest
from sim_robot.core.planner import PlanCanceled, PlanError, Planner

log = logging.getLogger(__name__)


class PlanWorker:
    """Plan the requests a robot's NavCore awaits, one at a time, on a thread of its own."""

    def __init__(
        self,
        planner: Planner,
        deliver: Callable[[PlanRequest, PlanOutcome], None],
        *,
        name: str,
        nice: int = 0,
    ) -> None:
        """``nice``: how much lower than the process the worker thread runs."""
        self._planner = planner
        self._nice = nice
        self._deliver = deliver
        self._name = name
        self._cond = threading.Condition()
        self._wanted: PlanRequest | None = None
        self._taken: PlanRequest | None = None
        """The last request planned (or abandoned): never planned again."""
        self._stopping = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)

    def start(self) -> None:
        """Start the worker thread."""
        self._thread.start()

    def want(self, request: PlanRequest | None) -> None:
        """Make ``request`` the one plan wanted (None: none); any other is dropped or abandoned."""
        with self._cond:
            if request is not self._wanted:
                self._wanted = request
                self._cond.notify_all()

    def close(self, timeout: float = 5.0) -> None:
        """Abandon any plan and stop the thread (bounded)."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)
            if self._thread.is_alive():
                log.warning("thread %s did not stop within %.1f s", self._name, timeout)

    def _canceled(self) -> bool:
        """Whether the plan under way is no longer wanted (the search's cancel checker)."""
        with self._cond:
            return self._stopping or self._wanted is not self._taken

    def _take(self) -> PlanRequest | None:
        """Wait for a wanted request not yet taken and take it; None once stopping."""
        with self._cond:
            self._cond.wait_for(
                lambda: (
                    self._stopping or (self._wanted is not None and self._wanted is not self._taken)
                )
            )
            if self._stopping:
                return None
            self._taken = self._wanted
            return self._taken

    def _loop(self) -> None:
        lower_this_thread(self._nice)
        while (request := self._take()) is not None:
            began = time.monotonic()
            outcome: PlanOutcome
            try:
                outcome = self._planner.plan(
                    request.start,
                    request.goal,
                    request.obstacles,
                    canceled=self._canceled,
                )
            except PlanCanceled as exc:
                log.debug("%s: plan %d abandoned: %s", self._name, request.seq, exc)
                continue
            except PlanError as exc:
                outcome = exc
            except Exception as exc:
                # A planner bug must not leave the goal waiting forever: it fails like a
                # planner plugin that throws (ComputePathToPose's UNKNOWN).
                log.exception("%s: planning failed", self._name)
                outcome = PlanError(Nav2Error.PLANNER_UNKNOWN, f"the planner failed: {exc}")
            log.debug(
                "%s: plan %d done in %.2f s", self._name, request.seq, time.monotonic() - began
            )
            try:
                self._deliver(request, outcome)
            except Exception:
                # Keep serving the robot's later plans.
                log.exception("%s: delivering plan %d failed", self._name, request.seq)
