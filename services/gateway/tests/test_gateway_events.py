"""EventHub: one bus subscription per robot, shared by the requests followed, ended with them."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from gateway.adapters.coordinator import EventHub, EventSubscription
from shared import keys
from shared.bus import Closeable, Sample
from shared.memory_bus import InMemoryBus


class CountingBus(InMemoryBus):
    """An in-memory bus that counts the subscriptions open on each key."""

    def __init__(self) -> None:
        super().__init__()
        self.open: dict[str, int] = {}

    def subscribe(self, key: str, callback: Callable[[Sample], None]) -> Closeable:
        handle = super().subscribe(key, callback)
        self.open[key] = self.open.get(key, 0) + 1
        counts = self.open

        class Counted:
            def close(self) -> None:
                counts[key] -= 1
                handle.close()

        return Counted()


def test_requests_of_a_robot_share_one_subscription_until_the_last_ends() -> None:
    bus = CountingBus()
    hub = EventHub(bus)
    robot_key = keys.request_events("bot1")

    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        first = EventSubscription(hub, "bot1", "r1", loop)
        second = EventSubscription(hub, "bot1", "r2", loop)
        other_robot = EventSubscription(hub, "bot2", "r1", loop)
        assert bus.open == {robot_key: 1, keys.request_events("bot2"): 1}

        bus.publish(keys.request_events("bot1", "r2"), b"for r2")
        bus.publish(keys.request_events("bot1", "nobody"), b"for nobody here")
        bus.publish(keys.request_events("bot1", "r1"), b"for r1")
        assert await first.get(timeout=2.0) == b"for r1"
        assert await second.get(timeout=2.0) == b"for r2"
        assert await other_robot.get(timeout=0.05) is None  # bot2's r1 is another request

        first.close()
        first.close()  # closing twice is harmless
        assert bus.open[robot_key] == 1
        second.close()
        assert bus.open[robot_key] == 0
        bus.publish(keys.request_events("bot1", "r2"), b"late")
        assert await second.get(timeout=0.05) is None

        again = EventSubscription(hub, "bot1", "r3", loop)
        assert bus.open[robot_key] == 1
        # A request followed twice (two sockets resuming it): each follower gets every event.
        twice = EventSubscription(hub, "bot1", "r3", loop)
        bus.publish(keys.request_events("bot1", "r3"), b"for r3")
        assert await again.get(timeout=2.0) == b"for r3"
        assert await twice.get(timeout=2.0) == b"for r3"
        again.close()
        bus.publish(keys.request_events("bot1", "r3"), b"again")
        assert await twice.get(timeout=2.0) == b"again"
        assert await again.get(timeout=0.05) is None
        twice.close()
        assert bus.open[robot_key] == 0
        other_robot.close()

    try:
        asyncio.run(scenario())
    finally:
        bus.close()


class SlowBus(CountingBus):
    """Declaring a subscription takes a while, as on a real session."""

    def subscribe(self, key: str, callback: Callable[[Sample], None]) -> Closeable:
        time.sleep(0.05)
        return super().subscribe(key, callback)


def test_followers_arriving_together_make_one_subscription() -> None:
    bus = SlowBus()
    hub = EventHub(bus)
    loop = asyncio.new_event_loop()
    try:
        with ThreadPoolExecutor(max_workers=8) as pool:
            subscriptions = list(
                pool.map(lambda i: EventSubscription(hub, "bot1", f"r{i}", loop), range(8))
            )
            assert bus.open == {keys.request_events("bot1"): 1}
            list(pool.map(EventSubscription.close, subscriptions))
        assert bus.open == {keys.request_events("bot1"): 0}
    finally:
        loop.close()
        bus.close()


def test_resubscribe_replaces_the_robots_subscription_and_keeps_delivering() -> None:
    bus = CountingBus()
    hub = EventHub(bus)
    robot_key = keys.request_events("bot1")

    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        hub.resubscribe("bot1")  # nobody follows bot1: nothing to renew
        assert bus.open == {}
        first = EventSubscription(hub, "bot1", "r1", loop)
        hub.resubscribe("bot1")
        assert bus.open == {robot_key: 1}  # the fresh one; the stale one is closed
        bus.publish(keys.request_events("bot1", "r1"), b"after")
        assert await first.get(timeout=2.0) == b"after"
        assert await first.get(timeout=0.05) is None  # delivered once, not twice
        first.close()
        assert bus.open == {robot_key: 0}

    try:
        asyncio.run(scenario())
    finally:
        bus.close()
