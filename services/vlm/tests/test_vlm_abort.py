"""Abort tokens and the deadline watchdog."""

from __future__ import annotations

import threading
import time

from vlm.adapters.abort import Abort, AbortReason, Deadlines


def test_the_first_reason_stands_and_hooks_run_once() -> None:
    abort = Abort()
    ran: list[str] = []
    with abort.hooked(lambda: ran.append("hook")):
        assert abort.reason is None and not abort.wait(0)
        assert abort.fire(AbortReason.CANCELED)
        assert not abort.fire(AbortReason.DEADLINE)
    assert abort.reason is AbortReason.CANCELED and abort.wait(0)
    assert ran == ["hook"]


def test_a_hook_runs_at_once_on_a_fired_token_and_never_after_its_block() -> None:
    abort = Abort()
    ran: list[str] = []
    with abort.hooked(lambda: ran.append("left")):
        pass
    abort.fire(AbortReason.CLOSED)
    assert ran == []
    with abort.hooked(lambda: ran.append("late")):
        assert ran == ["late"]


def test_wait_returns_when_another_thread_fires() -> None:
    abort = Abort()
    timer = threading.Timer(0.05, abort.fire, args=(AbortReason.CANCELED,))
    timer.start()
    started = time.monotonic()
    assert abort.wait(10.0)
    assert time.monotonic() - started < 5.0
    timer.join()


def test_deadlines_fire_in_time_order_and_spare_ended_calls() -> None:
    deadlines = Deadlines()
    try:
        late, early, ended = Abort(), Abort(), Abort()
        now = time.monotonic()
        with deadlines.watch(late, now + 0.3), deadlines.watch(early, now + 0.1):
            with deadlines.watch(ended, now + 0.05):
                pass
            assert early.wait(5.0)
            assert early.reason is AbortReason.DEADLINE and late.reason is None
            assert time.monotonic() - now >= 0.1
            assert late.wait(5.0) and late.reason is AbortReason.DEADLINE
        time.sleep(0.1)  # well past the ended call's time
        assert ended.reason is None
    finally:
        deadlines.close()


def test_a_token_fired_otherwise_keeps_its_reason() -> None:
    deadlines = Deadlines()
    try:
        abort = Abort()
        with deadlines.watch(abort, time.monotonic() + 0.05):
            abort.fire(AbortReason.CANCELED)
            time.sleep(0.1)
        assert abort.reason is AbortReason.CANCELED
    finally:
        deadlines.close()
