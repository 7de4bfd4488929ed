"""Each robot's requests: the bounded journal in memory, the one it works on, the busy policy,
and what a restart does with the requests left unfinished."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence
from enum import StrEnum

from coordinator.core.lifecycle import RequestRun, RunJournal
from shared.messages import ErrorCode, ErrorInfo, RequestStage


class BusyPolicy(StrEnum):
    """What a new request does to a robot that is already busy with one."""

    PREEMPT = "preempt"
    """The active request is canceled (its terminal event names the new one)."""
    REJECT = "reject"
    """The new request is refused with ``busy``."""


def after_restart(run: RequestRun) -> ErrorInfo | None:
    """Decide what a restarted coordinator does with an unfinished run from its journal.

    None: the robot may have the run's goal — navigating, whether or not Nav2's answer with the
    goal id was kept — so the pipeline takes it on (follows it, or stops it and says so).
    Otherwise the error to end it with: nothing carries it on.
    """
    if run.stage is RequestStage.NAVIGATING:
        return None
    message = f"The coordinator restarted before the robot had a goal (while {run.stage})"
    return ErrorInfo(code=ErrorCode.INTERRUPTED, message=message)


class DuplicateRequest(ValueError):
    """A request id that the robot's journal already holds."""


class RobotBusy(RuntimeError):
    """The robot has an active request and the policy is to reject new ones."""

    def __init__(self, active_request: str) -> None:
        super().__init__(f"the robot is busy with request {active_request}")
        self.active_request = active_request


class RequestBook:
    """One robot's requests: a bounded journal and the request it is working on."""

    def __init__(self, robot: str, *, journal_size: int, policy: BusyPolicy) -> None:
        self.robot = robot
        self.journal_size = journal_size
        self.policy = policy
        self._runs: OrderedDict[str, RequestRun] = OrderedDict()
        self._active: RequestRun | None = None
        self._journal: RunJournal | None = None
        self._lock = threading.Lock()

    def open(self, run: RequestRun) -> RequestRun | None:
        """Accept ``run`` as the robot's active request; return the active one it displaces.

        Raises :class:`DuplicateRequest` or, under the ``reject`` policy, :class:`RobotBusy`.
        The caller cancels the displaced request (``preempt`` policy). An estimate-only request
        (``navigate`` false) never moves the robot, so it neither waits for nor displaces the
        active one: it is journaled beside it.
        """
        with self._lock:
            if run.request_id in self._runs:
                raise DuplicateRequest(f"request id {run.request_id} is already in use")
            if self._journal is not None:
                run.keep_in(self._journal)
            if not run.navigate:
                run.accept()
                self._runs[run.request_id] = run
                self._evict()
                return None
            active = self._active_run()
            if active is not None and self.policy is BusyPolicy.REJECT:
                raise RobotBusy(active.request_id)
            run.accept()
            self._runs[run.request_id] = run
            self._active = run
            self._evict()
        return active

    def restore(self, runs: Sequence[RequestRun], journal: RunJournal) -> None:
        """Take back the requests ``journal`` kept (oldest first) and keep new ones in it.

        The caller ends or resumes every unfinished one (:func:`after_restart`); the newest
        to be resumed is the robot's active request.
        """
        with self._lock:
            self._journal = journal
            for run in runs:
                run.keep_in(journal)
                self._runs[run.request_id] = run
                if not run.terminal and after_restart(run) is None:
                    self._active = run
            self._evict()

    def get(self, request_id: str) -> RequestRun | None:
        """Return a request still in the journal."""
        with self._lock:
            return self._runs.get(request_id)

    def runs(self) -> list[RequestRun]:
        """Return the journal, oldest first."""
        with self._lock:
            return list(self._runs.values())

    def active(self) -> RequestRun | None:
        """Return the request the robot is working on, if any."""
        with self._lock:
            return self._active_run()

    def _active_run(self) -> RequestRun | None:
        if self._active is None or self._active.terminal:
            return None
        return self._active

    def _evict(self) -> None:
        # Only finished requests leave the journal: a running one must stay reachable.
        while len(self._runs) > self.journal_size:
            oldest = next((rid for rid, run in self._runs.items() if run.terminal), None)
            if oldest is None:
                return
            del self._runs[oldest]
