"""Cost of the coordinator's durable journal per request and per event.

Run: ``.venv/bin/python bench/journal.py [requests]`` (default 300 per case).

A request's life in the journal, written as the coordinator writes it:

- submit: ``RequestJournal.opened`` — the request row and its ``accepted`` event in one commit,
  on the submit handler's thread before the reply (the only write on a request's own way);
- goal: ``updated`` — the robot's goal id, on the request's thread once Nav2 took the goal;
- events: ``append`` — the eight later events of a request, by the event publisher, one commit
  per batch: one event per commit (an idle coordinator) and ten (ten robots' events queued
  while the previous batch was on its way);
- submit, 10 at once: ten submits at the same moment (ten robots asked at once), then 10 ms
  of rest, per call, wall time (they take turns on the journal's lock, as the coordinator
  opens requests one at a time anyway);

each with ``synchronous=NORMAL`` (the default: durable across a crash of the coordinator) and
with ``journal_fsync`` (durable across a power cut). The journal is a temporary file on the
disk of the current directory (the coordinator's state dir is on the same disk here). Figures
are µs per call or per event: p50 / p95.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from coordinator.adapters.journal import RequestJournal
from coordinator.core.lifecycle import RequestRun
from shared.messages import RequestEvent, RequestStage

S = RequestStage
LATER = [S.CAPTURING, S.LOCATING, S.GROUNDING, S.NAVIGATING, S.NAVIGATING, S.NAVIGATING]
LATER += [S.NAVIGATING, S.SUCCEEDED]


def pcts(us: list[float]) -> str:
    q = statistics.quantiles(us, n=20)
    return f"p50 {statistics.median(us):7.1f}  p95 {q[18]:7.1f} µs"


def accepted(robot: str, request_id: str) -> tuple[RequestRun, RequestEvent]:
    """A run and its ``accepted`` event, as a submit makes them (not yet journaled)."""
    events: list[RequestEvent] = []
    run = RequestRun(
        robot=robot, request_id=request_id, text="I need to send a letter", publish=events.append
    )
    run.accept()
    return run, events[0]


def later_events(robot: str, request_id: str) -> list[RequestEvent]:
    """A request's eight events after ``accepted``, of a typical size."""
    return [
        RequestEvent(
            request_id=request_id,
            robot=robot,
            seq=seq,
            stage=stage,
            message=f"On the way: {seq}.0 m to go" if stage is S.NAVIGATING else f"now {stage}",
            reply="You can send the letter by placing it in the mailbox."
            if stage is S.GROUNDING
            else None,
        )
        for seq, stage in enumerate(LATER, start=1)
    ]


def timed(call: Callable[[], object]) -> float:
    t = time.perf_counter()
    call()
    return (time.perf_counter() - t) * 1e6


def case(path: Path, requests: int, fsync: bool) -> None:
    journal = RequestJournal(path, max_per_robot=200, max_age_s=3600.0, fsync=fsync)
    submit: list[float] = []
    goal: list[float] = []
    single: list[float] = []
    batched: list[float] = []
    queued: list[RequestEvent] = []
    for i in range(requests):
        run, first = accepted("bench", f"r{i}")
        submit.append(timed(lambda: journal.opened(run, first)))  # noqa: B023 - called at once
        run.attach_goal(f"goal-{i}")  # not kept: this run is in no journal
        goal.append(timed(lambda: journal.updated(run)))  # noqa: B023
        for event in later_events("bench", f"r{i}"):
            single.append(timed(lambda: journal.append([event])))  # noqa: B023
        queued += later_events("bench", f"q{i}")
        if len(queued) >= 10:
            batch, queued = queued[:10], queued[10:]
            batched.append(timed(lambda: journal.append(batch)) / len(batch))  # noqa: B023

    threaded: list[float] = []
    lock = threading.Lock()
    barrier = threading.Barrier(10)

    def submitter(k: int, rounds: int) -> None:
        made = [accepted(f"t{k}", f"t{k}-{i}") for i in range(rounds)]
        mine = []
        for run, first in made:
            barrier.wait()  # ten robots asked at the same moment, then a pause
            mine.append(timed(lambda: journal.opened(run, first)))  # noqa: B023
            time.sleep(0.01)
        with lock:
            threaded.extend(mine)

    rounds = max(10, requests // 10)
    threads = [threading.Thread(target=submitter, args=(k, rounds)) for k in range(10)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    journal.close()

    print(f"-- synchronous={'FULL (journal_fsync)' if fsync else 'NORMAL (default)'}")
    print(f"  submit: request + accepted event, 1 commit   {pcts(submit)}")
    print(f"  goal id, 1 commit                            {pcts(goal)}")
    print(f"  event, 1 per commit                          {pcts(single)}")
    print(f"  event, 10 per commit (per event)             {pcts(batched)}")
    print(f"  submit, 10 at once (per call)                {pcts(threaded)}")


def main(argv: list[str]) -> None:
    requests = int(argv[0]) if argv else 300
    print("== coordinator journal: cost per write (bench/journal.py)")
    with tempfile.TemporaryDirectory(dir=os.getcwd(), prefix=".bench-journal-") as tmp:
        for fsync in (False, True):
            name = "fsync" if fsync else "normal"
            count = max(30, requests // 10) if fsync else requests
            case(Path(tmp) / f"journal-{name}.sqlite3", count, fsync)


if __name__ == "__main__":
    main(sys.argv[1:])
