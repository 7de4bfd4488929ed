"""The coordinator's public keys: submit, record, cancel, status and history per robot, and
the object memory (:class:`MemoryKeeper`).

Each accepted request runs its pipeline on a worker thread; its events are journaled and
published on ``requests/<id>/events`` as they happen, in order, by the :class:`EventPublisher`.
At start the journal's requests come back: their records answer again, and each unfinished one
is followed on the robot (its goal is there) or ended ``interrupted``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from pydantic import ValidationError

from coordinator.adapters.events import EventPublisher
from coordinator.adapters.intents import IntentAnswers, asking_run
from coordinator.adapters.journal import JournalError, RequestJournal
from coordinator.adapters.memory import MemoryKeeper
from coordinator.adapters.pipeline import RequestPipeline
from coordinator.adapters.robot import RobotLink
from coordinator.adapters.vision import Vision
from coordinator.config import CoordinatorSettings
from coordinator.core.book import DuplicateRequest, RobotBusy, after_restart
from coordinator.core.intent import read as read_intent
from coordinator.core.lifecycle import CancelOutcome, RequestRun, new_request_id
from shared import keys
from shared.bus import Bus, Query, reply_error, reply_model
from shared.errors import first_error
from shared.messages import (
    CancelReply,
    ErrorCode,
    ErrorInfo,
    HistoryQuery,
    Intent,
    NavGoal,
    Point3,
    RequestEvent,
    RequestStage,
    SubmitReply,
    SubmitRequest,
    decode,
)
from shared.runtime import Handles, Workers

log = logging.getLogger(__name__)

SERVICE = "coordinator"


def _request_id(key: str, prefix: str, suffix: str = "") -> str | None:
    """Return the request id chunk of ``key`` (``None`` if it is a pattern, not one id)."""
    rest = key.removeprefix(prefix).removesuffix(suffix)
    if not rest or "/" in rest or "*" in rest or "$" in rest:
        return None
    return rest


class CoordinatorService:
    """Request lifecycle for every configured robot."""

    def __init__(self, bus: Bus, settings: CoordinatorSettings) -> None:
        names = [robot.name for robot in settings.robots]
        if len(set(names)) != len(names):
            raise ValueError(f"robot names must be unique: {names}")
        self._bus = bus
        self._settings = settings
        self.links = {robot.name: RobotLink(bus, robot, settings) for robot in settings.robots}
        self.memory = MemoryKeeper(bus, settings)
        self._pipeline = RequestPipeline(bus, settings, self.memory)
        self._intents = IntentAnswers(Vision(bus, settings), settings, self.memory.memory)
        self._events = EventPublisher(bus)
        self._journal: RequestJournal | None = None
        self._handles = Handles()
        # Bounded: a flood of requests waits for a worker (and a preempted one that waited
        # ends at once) instead of a thread each.
        self._workers = Workers(log, max_workers=settings.workers, prefix="coordinator-request")
        self._closing = threading.Event()
        self._open_lock = threading.Lock()

    def start(self) -> None:
        """Open the journal, connect to each robot's sensors, take back its journaled requests,
        serve the public keys, deal with the requests left unfinished, declare liveliness.

        Raises :class:`JournalError` when the journal file cannot be opened or created.
        """
        settings = self._settings
        self._journal = RequestJournal(
            settings.journal_path,
            max_per_robot=settings.journal_size,
            max_age_s=settings.journal_max_age_s,
            fsync=settings.journal_fsync,
        )
        self._events.start(self._journal)
        self.memory.start(self._journal, self.links)
        unfinished: list[tuple[RobotLink, RequestRun]] = []
        for link in self.links.values():
            link.start()
            unfinished += [(link, run) for run in self._restore(link, self._journal)]
            name = link.name
            self._handles.add(
                self._bus.serve(keys.requests(name), self._bind(self._on_submit, link)),
                self._bus.serve(keys.request(name, keys.ANY), self._bind(self._on_record, link)),
                self._bus.serve(
                    keys.request_cancel(name, keys.ANY), self._bind(self._on_cancel, link)
                ),
                self._bus.serve(keys.robot_status(name), self._bind(self._on_status, link)),
                self._bus.serve(keys.request_history(name), self._bind(self._on_history, link)),
            )
        # A navigation whose navigator vanishes follows the robot's own status instead.
        self._handles.add(self._bus.watch_tokens(keys.alive("navigator"), self._on_navigator))
        for link, run in unfinished:
            error = after_restart(run)
            if error is None:
                log.info(
                    "%s: following request %s on the robot after a restart (goal %s)",
                    link.name,
                    run.request_id,
                    run.goal_id,
                )
                self._workers.spawn(f"resume-{run.request_id}", self._pipeline.resume, link, run)
            else:
                run.fail(error)
        self._handles.add(self._bus.declare_token(keys.alive(SERVICE, self._settings.instance)))
        log.info("coordinator serving robots %s", list(self.links))

    def close(self, join_timeout_s: float = 5.0) -> None:
        """End every open request (canceling navigations), then undeclare everything."""
        reason = "the coordinator is shutting down"
        with self._open_lock:
            self._closing.set()
            open_runs = [
                run for link in self.links.values() for run in link.book.runs() if not run.terminal
            ]
        for run in open_runs:
            run.request_cancel(reason)
        deadline = time.monotonic() + join_timeout_s
        self._workers.close(deadline - time.monotonic())
        for run in open_runs:
            # Nobody will wait any longer: end what is still open, and say so truthfully of a
            # navigation whose stop the robot has not confirmed.
            if run.stage is RequestStage.NAVIGATING:
                run.fail(
                    ErrorInfo(
                        code=ErrorCode.STOP_UNCONFIRMED,
                        message="The coordinator shut down before the robot confirmed that it "
                        "stopped: it may still be moving",
                    )
                )
            else:
                run.end_canceled(f"Canceled: {reason}")
        self._events.close(max(0.5, deadline - time.monotonic()))
        self.memory.close(max(0.5, deadline - time.monotonic()))
        if self._journal is not None:
            self._journal.close()
        self._handles.close()
        for link in self.links.values():
            link.close()

    # ------------------------------------------------------------ handlers

    @staticmethod
    def _bind(
        method: Callable[[RobotLink, Query], None], link: RobotLink
    ) -> Callable[[Query], None]:
        return lambda query: method(link, query)

    def _on_submit(self, link: RobotLink, query: Query) -> None:
        try:
            submit = decode(SubmitRequest, query.payload)
        except ValidationError as exc:
            reply_error(
                query, ErrorCode.INVALID_REQUEST, f"invalid SubmitRequest: {first_error(exc)}"
            )
            return
        if submit.answer_to is not None and submit.option is not None:
            asked = link.book.get(submit.answer_to)
            if asked is None:
                reply_error(
                    query,
                    ErrorCode.UNKNOWN_REQUEST,
                    f"no request {submit.answer_to} on {link.name}",
                )
                return
            reply_model(query, self._intents.choose(asked, submit.option))
            return
        asking = asking_run(link)
        reading = read_intent(submit.text, asking.choices if asking is not None else None)
        if reading.intent is Intent.NAVIGATE:
            self._open(link, query, submit)
        elif reading.intent is Intent.GO_BACK:
            self._go_back(link, query, submit)
        else:
            reply_model(query, self._intents.answer(link, reading))

    def _go_back(self, link: RobotLink, query: Query, submit: SubmitRequest) -> None:
        """A request to where the robot's last drive started, without looking."""
        start = next(
            (
                run.start
                for run in reversed(link.book.runs())
                if run.start is not None and run.navigate and run.goal_id is not None
            ),
            None,
        )
        if start is None:
            reply = "I have no earlier starting point to go back to."
            reply_model(
                query, SubmitReply(request_id="", accepted=True, intent=Intent.GO_BACK, reply=reply)
            )
            return
        goal = NavGoal(
            frame_id=start.frame_id, position=Point3(x=start.x, y=start.y), yaw=start.yaw
        )
        message = f"Going back to where I started, at ({start.x:.2f}, {start.y:.2f})"
        self._open(
            link,
            query,
            submit,
            intent=Intent.GO_BACK,
            destination="place where I started",
            work=lambda run: self._pipeline.go_to(link, run, goal, message),
            reply=message + ".",
        )

    def _open(
        self,
        link: RobotLink,
        query: Query,
        submit: SubmitRequest,
        *,
        intent: Intent = Intent.NAVIGATE,
        destination: str | None = None,
        work: Callable[[RequestRun], None] | None = None,
        reply: str | None = None,
    ) -> None:
        """Open a request for ``submit`` and run its pipeline (``work``: a pipeline of its own)."""
        request_id = submit.request_id or new_request_id()
        run = RequestRun(
            robot=link.name,
            request_id=request_id,
            text=submit.text,
            publish=self._publisher(link.name, request_id),
            progress_interval_s=self._settings.progress_interval_s,
            navigate=submit.navigate,
            start=link.status().pose,
            destination=destination,
        )
        # A new destination supersedes a question left unanswered (whatever the busy policy).
        asking = asking_run(link)
        if asking is not None:
            asking.request_cancel(f"superseded by request {request_id}")
        # close() lists the open requests under this lock: a request is either opened before
        # that (and so canceled, its events published, at close) or refused here.
        with self._open_lock:
            if self._closing.is_set():
                error = ErrorInfo(
                    code=ErrorCode.SERVICE_UNAVAILABLE, message="the coordinator is shutting down"
                )
                reply_model(query, SubmitReply(request_id=request_id, accepted=False, error=error))
                return
            try:
                displaced = link.book.open(run)
            except DuplicateRequest as exc:
                reply_error(query, ErrorCode.INVALID_REQUEST, str(exc))
                return
            except RobotBusy as exc:
                reply_model(
                    query,
                    SubmitReply(
                        request_id=request_id,
                        accepted=False,
                        error=ErrorInfo(
                            code=ErrorCode.BUSY,
                            message=f"{link.name} is busy with request {exc.active_request}",
                        ),
                    ),
                )
                return
            except JournalError as exc:
                # Accepted means journaled: a request that could be lost is refused.
                error = ErrorInfo(code=ErrorCode.INTERNAL, message=str(exc))
                reply_model(query, SubmitReply(request_id=request_id, accepted=False, error=error))
                return
            if displaced is not None:
                displaced.request_cancel(f"superseded by request {request_id}")
            if work is None:
                self._workers.spawn(f"request-{request_id}", self._pipeline.run, link, run)
            else:
                self._workers.spawn(f"request-{request_id}", work, run)
        reply_model(
            query, SubmitReply(request_id=request_id, accepted=True, intent=intent, reply=reply)
        )

    def _on_record(self, link: RobotLink, query: Query) -> None:
        prefix = f"{keys.requests(link.name)}/"
        if query.key.removeprefix(prefix) == keys.ANY:
            # `requests/*` lists the journal: one reply per request, on its own key.
            for listed in link.book.runs():
                reply_model(query, listed.record(), key=keys.request(link.name, listed.request_id))
            return
        run = self._named(link, query, "", "ask for one request id, or * for all")
        if run is not None:
            reply_model(query, run.record())

    def _on_cancel(self, link: RobotLink, query: Query) -> None:
        run = self._named(link, query, "/cancel", "cancel one request id, not a pattern")
        if run is None:
            return
        outcome = run.request_cancel("cancel requested")
        messages = {
            CancelOutcome.CANCELED: "The request is canceled",
            CancelOutcome.PENDING: "Stopping the robot; the request ends once the navigation does",
            CancelOutcome.ENDED: f"The request had already ended ({run.stage})",
        }
        reply_model(
            query,
            CancelReply(
                request_id=run.request_id,
                accepted=outcome is not CancelOutcome.ENDED,
                message=messages[outcome],
            ),
        )

    @staticmethod
    def _named(link: RobotLink, query: Query, suffix: str, refusal: str) -> RequestRun | None:
        """The request the query's key names (before ``suffix``); None once the query was
        answered with an error: ``refusal`` for a pattern, ``unknown_request`` for no such id."""
        request_id = _request_id(query.key, f"{keys.requests(link.name)}/", suffix)
        if request_id is None:
            reply_error(query, ErrorCode.INVALID_REQUEST, refusal)
            return None
        run = link.book.get(request_id)
        if run is None:
            reply_error(query, ErrorCode.UNKNOWN_REQUEST, f"no request {request_id} on {link.name}")
        return run

    def _on_navigator(self, token: str, alive: bool) -> None:
        log.log(
            logging.INFO if alive else logging.WARNING,
            "navigator %s %s",
            token,
            "is alive" if alive else "is gone",
        )
        for link in self.links.values():
            link.nav.on_navigator(alive)

    def _on_status(self, link: RobotLink, query: Query) -> None:
        reply_model(query, link.status())

    def _on_history(self, link: RobotLink, query: Query) -> None:
        try:
            page = decode(HistoryQuery, query.payload) if query.payload else HistoryQuery()
        except ValidationError as exc:
            reply_error(
                query, ErrorCode.INVALID_REQUEST, f"invalid HistoryQuery: {first_error(exc)}"
            )
            return
        if self._journal is None:
            reply_error(query, ErrorCode.SERVICE_UNAVAILABLE, "the journal is not open")
            return
        reply_model(query, self._journal.history(link.name, limit=page.limit, before=page.before))

    # ------------------------------------------------------------ plumbing

    def _restore(self, link: RobotLink, journal: RequestJournal) -> list[RequestRun]:
        """Put the robot's journaled requests back in its book; return the unfinished ones."""
        runs = [
            RequestRun.restore(
                kept.record,
                navigate=kept.navigate,
                cancel_reason=kept.cancel_reason,
                publish=self._publisher(link.name, kept.record.request_id),
                progress_interval_s=self._settings.progress_interval_s,
                start=kept.start,
            )
            for kept in journal.restore(link.name)
        ]
        link.book.restore(runs, journal)
        unfinished = [run for run in runs if not run.terminal]
        if runs:
            log.info(
                "%s: %d requests back from the journal, %d of them unfinished",
                link.name,
                len(runs),
                len(unfinished),
            )
        return unfinished

    def _publisher(self, robot: str, request_id: str) -> Callable[[RequestEvent], None]:
        key = keys.request_events(robot, request_id)
        return lambda event: self._events.publish(key, event)
