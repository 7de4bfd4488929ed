"""ZenohBus and InMemoryBus give the same answers to the same calls (real router on loopback)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from functools import partial

import pytest

from shared import keys
from shared.bus import (
    Bus,
    BusError,
    Cancellation,
    Query,
    fetch_latched,
    query_model,
    reply_error,
    reply_model,
)
from shared.memory_bus import InMemoryBus
from shared.messages import ErrorCode, SubmitReply
from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session, zenoh_config


@pytest.fixture(params=["memory", "zenoh"])
def buses(request: pytest.FixtureRequest) -> Iterator[tuple[Bus, Bus]]:
    if request.param == "memory":
        bus = InMemoryBus()
        yield bus, bus
        bus.close()
        return
    endpoint = request.getfixturevalue("router")
    settings = ZenohSettings(connect=[endpoint])
    with open_session(settings) as s1, open_session(settings) as s2:
        a, b = ZenohBus(s1), ZenohBus(s2)
        yield a, b
        a.close()
        b.close()


def _reply(query: Query, payload: bytes) -> None:
    query.reply(payload)


def _settle(bus: Bus) -> None:
    # Declarations travel through the router; give them a moment on the real network.
    if isinstance(bus, ZenohBus):
        time.sleep(0.3)


def test_publish_reaches_matching_subscribers_only(buses: tuple[Bus, Bus]) -> None:
    a, b = buses
    got: list[tuple[str, bytes, bytes | None]] = []
    done = threading.Event()

    def on_sample(sample) -> None:
        got.append((sample.key, sample.payload, sample.attachment))
        done.set()

    sub = a.subscribe(keys.request_events("bot1"), on_sample)
    _settle(a)
    b.publish(keys.request_events("bot2", "r1"), b"other robot")
    b.publish(keys.request_events("bot1", "r1"), b"event", attachment=b"meta")
    assert done.wait(5)
    assert got == [(keys.request_events("bot1", "r1"), b"event", b"meta")]
    sub.close()


def test_query_gets_model_replies_and_errors(buses: tuple[Bus, Bus]) -> None:
    a, b = buses

    def handler(query: Query) -> None:
        if query.payload == b"bad":
            reply_error(query, ErrorCode.INVALID_REQUEST, "text is empty")
        else:
            reply_model(query, SubmitReply(request_id="r1", accepted=True))

    q = a.serve(keys.requests("bot1"), handler)
    _settle(a)
    reply = query_model(b, keys.requests("bot1"), SubmitReply, b"ok", timeout=5, service="coord")
    assert reply.accepted
    with pytest.raises(BusError) as err:
        query_model(b, keys.requests("bot1"), SubmitReply, b"bad", timeout=5, service="coord")
    assert err.value.error.code is ErrorCode.INVALID_REQUEST
    q.close()


def test_query_with_nobody_serving_is_service_unavailable(buses: tuple[Bus, Bus]) -> None:
    _, b = buses
    start = time.monotonic()
    with pytest.raises(BusError) as err:
        query_model(b, keys.requests("ghost"), SubmitReply, b"", timeout=1, service="coordinator")
    assert err.value.error.code is ErrorCode.SERVICE_UNAVAILABLE
    assert "coordinator" in err.value.error.message
    assert time.monotonic() - start < 3


def test_a_queryable_that_does_not_answer_in_time_ends_the_query_with_a_timeout(
    buses: tuple[Bus, Bus],
) -> None:
    a, b = buses
    release = threading.Event()

    def stuck(query: Query) -> None:
        release.wait(5)

    served = [
        a.serve(keys.robot_status("bot1"), lambda q: q.reply(b"bot1")),
        a.serve(keys.robot_status("bot2"), stuck),
    ]
    _settle(a)
    try:
        replies = b.query(keys.robot_status(), timeout=1.5)
        # The answers that came, and Zenoh's own error for the rest.
        assert sorted((r.ok, r.payload) for r in replies) == [(False, b"Timeout"), (True, b"bot1")]
        with pytest.raises(BusError) as err:
            query_model(b, keys.robot_status("bot2"), SubmitReply, timeout=1, service="coord")
        assert err.value.timed_out and "did not answer within 1 s" in err.value.error.message
        cancel = Cancellation()
        cancel.cancel()
        assert b.query(keys.robot_status("bot2"), timeout=5, cancel=cancel) == []
    finally:
        release.set()
        for s in served:
            s.close()


def test_wildcard_query_collects_every_robot(buses: tuple[Bus, Bus]) -> None:
    a, b = buses
    served = [
        a.serve(keys.robot_status(r), partial(_reply, payload=r.encode())) for r in ("bot1", "bot2")
    ]
    _settle(a)
    replies = b.query(keys.robot_status(), timeout=3)
    assert sorted(r.payload for r in replies) == [b"bot1", b"bot2"]
    assert sorted(r.key for r in replies) == [keys.robot_status("bot1"), keys.robot_status("bot2")]
    for s in served:
        s.close()


def test_liveliness_tokens(buses: tuple[Bus, Bus]) -> None:
    a, b = buses
    token = a.declare_token(keys.alive("coordinator", "c1"))
    _settle(a)
    assert b.alive(keys.alive("coordinator"), timeout=2) == [keys.alive("coordinator", "c1")]
    token.close()
    _settle(a)
    assert b.alive(keys.alive("coordinator"), timeout=2) == []


def test_a_concrete_key_is_answered_by_one_replica(buses: tuple[Bus, Bus]) -> None:
    a, b = buses
    # Two instances of one service: a query must not make both do the work.
    served = [a.serve(keys.vlm_locate(), partial(_reply, payload=n)) for n in (b"one", b"two")]
    _settle(a)
    replies = b.query(keys.vlm_locate(), timeout=3)
    assert len(replies) == 1 and replies[0].payload in (b"one", b"two")
    for s in served:
        s.close()


def test_an_inline_handler_answers_on_the_receiving_thread(buses: tuple[Bus, Bus]) -> None:
    a, b = buses
    threads: list[str] = []

    def handler(query: Query) -> None:
        threads.append(threading.current_thread().name)
        if query.payload == b"boom":
            raise RuntimeError("handler bug")
        reply_model(query, SubmitReply(request_id="r1", accepted=True))

    served = a.serve(keys.requests("bot1"), handler, inline=True)
    _settle(a)
    reply = query_model(b, keys.requests("bot1"), SubmitReply, b"ok", timeout=5, service="coord")
    assert reply.accepted
    # A handler's exception is still an internal error to the asker, not a timeout.
    with pytest.raises(BusError) as err:
        query_model(b, keys.requests("bot1"), SubmitReply, b"boom", timeout=5, service="coord")
    assert err.value.error.code is ErrorCode.INTERNAL
    if isinstance(a, ZenohBus):
        assert not any(name.startswith("bus") for name in threads), threads  # not the pool
    else:  # a session answering itself: on the asker's thread
        assert threads == [threading.current_thread().name] * 2, threads
    served.close()


def test_a_handler_not_inline_answers_on_a_worker(buses: tuple[Bus, Bus]) -> None:
    a, b = buses
    threads: list[str] = []

    def handler(query: Query) -> None:
        threads.append(threading.current_thread().name)
        query.reply(b"ok")

    served = a.serve(keys.requests("bot1"), handler)
    _settle(a)
    [reply] = b.query(keys.requests("bot1"), timeout=5)
    assert reply.payload == b"ok"
    assert threads != [threading.current_thread().name], threads
    served.close()


def test_a_reliable_burst_arrives_whole(router: str) -> None:
    # Zenoh's default for a put drops it when the link's queue is full (here 9 in 10 of
    # these were lost); a reliable one waits.
    settings = ZenohSettings(connect=[router])
    count = 2000
    with open_session(settings) as s1, open_session(settings) as s2:
        publisher, subscriber = ZenohBus(s1), ZenohBus(s2)
        got: list[bytes] = []
        done = threading.Event()

        def on_sample(sample) -> None:
            got.append(sample.payload)
            if len(got) == count:
                done.set()

        sub = subscriber.subscribe(keys.request_events("bot1"), on_sample)
        _settle(subscriber)
        payload = b"e" * 20_000
        for i in range(count):
            publisher.publish(keys.request_events("bot1", f"r{i % 50}"), payload, reliable=True)
        assert done.wait(20), f"{len(got)} of {count} arrived"
        sub.close()
        publisher.close()
        subscriber.close()


def test_latched_samples_come_from_the_key_or_from_a_bridge_style_cache(router: str) -> None:
    # zenoh-bridge-ros2dds latches transient-local topics in an AdvancedPublisher cache.
    import zenoh
    import zenoh.ext

    settings = ZenohSettings(connect=[router])
    bridge_conf = zenoh_config(settings)
    bridge_conf.insert_json5("timestamping/enabled", "true")  # the bridge runs with it on
    with zenoh.open(bridge_conf) as robot_side, open_session(settings) as s2:
        bus = ZenohBus(s2)
        try:
            key = "bot1/tf_static"
            publisher = zenoh.ext.declare_advanced_publisher(
                robot_side, key, cache=zenoh.ext.CacheConfig(max_samples=1)
            )
            publisher.put(b"old")
            publisher.put(b"latest")
            time.sleep(
                0.3
            )  # the sample was published before anyone listened: only the cache has it
            [reply] = fetch_latched(bus, key, timeout=3)
            assert (reply.key, reply.payload) == (key, b"latest")
            publisher.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub lacks the type

            # A plain queryable on the key itself (the simulator's way) is asked first.
            served = ZenohBus(robot_side).serve("bot1/map", lambda q: q.reply(b"grid"))
            time.sleep(0.3)
            assert [r.payload for r in fetch_latched(bus, "bot1/map", timeout=3)] == [b"grid"]
            served.close()
            assert fetch_latched(bus, "bot1/nothing", timeout=1) == []
        finally:
            bus.close()


def test_a_cancelled_query_returns_at_once(buses: tuple[Bus, Bus]) -> None:
    a, b = buses
    release = threading.Event()

    def slow(query: Query) -> None:
        release.wait(5)
        reply_model(query, SubmitReply(request_id="r1", accepted=True))

    handle = a.serve("test/cancel/slow", slow)
    _settle(a)
    cancel = Cancellation()
    threading.Timer(0.2, cancel.cancel).start()
    started = time.monotonic()
    try:
        with pytest.raises(BusError) as caught:
            query_model(
                b, "test/cancel/slow", SubmitReply, timeout=5, service="slow", cancel=cancel
            )
        assert time.monotonic() - started < 2.0
        assert "abandoned" in caught.value.error.message
        assert not caught.value.timed_out
    finally:
        release.set()
        handle.close()


def test_no_answerer_and_a_timeout_are_told_apart(buses: tuple[Bus, Bus]) -> None:
    a, b = buses
    with pytest.raises(BusError) as missing:
        query_model(b, "test/cancel/nobody", SubmitReply, timeout=2, service="nobody")
    assert not missing.value.timed_out
    assert "none is running" in missing.value.error.message

    release = threading.Event()

    def answer_late(_query: Query) -> None:
        release.wait(3)

    handle = a.serve("test/cancel/late", answer_late)
    _settle(a)
    try:
        with pytest.raises(BusError) as late:
            query_model(b, "test/cancel/late", SubmitReply, timeout=0.5, service="late")
        assert late.value.timed_out
        assert late.value.error.code is ErrorCode.SERVICE_UNAVAILABLE
        assert "did not answer within 0.5 s" in late.value.error.message
    finally:
        release.set()
        handle.close()


def test_token_watchers_see_tokens_come_and_go(buses: tuple[Bus, Bus]) -> None:
    a, b = buses
    seen: list[tuple[str, bool]] = []
    changed = threading.Condition()

    def on_token(key: str, alive: bool) -> None:
        with changed:
            seen.append((key, alive))
            changed.notify_all()

    def wait_for(entry: tuple[str, bool]) -> None:
        with changed:
            assert changed.wait_for(lambda: entry in seen, timeout=5), seen

    first = a.declare_token(keys.alive("navigator", "n1"))
    _settle(a)
    watch = b.watch_tokens(keys.alive("navigator"), on_token)
    try:
        wait_for((keys.alive("navigator", "n1"), True))  # already alive: from history
        second = a.declare_token(keys.alive("navigator", "n2"))
        wait_for((keys.alive("navigator", "n2"), True))
        first.close()
        wait_for((keys.alive("navigator", "n1"), False))
        other = a.declare_token(keys.alive("vlm", "v1"))
        _settle(a)
        assert all("vlm" not in key for key, _ in seen)
        other.close()
        second.close()
    finally:
        watch.close()
