"""Which requests no longer want their locate answer: a bounded memory of cancelled ids.

The coordinator publishes ``keys.vlm_cancel(<id>)`` when a request is cancelled or preempted.
That publication and the request's locate query travel separately, so the cancel may come
first: the id is remembered for a while, so a locate that arrives after its cancel is refused
at once. Memory is bounded both ways: an id is forgotten ``ttl_s`` after its cancel (no locate
is still on its way by then: the coordinator's own wait is shorter), and only the newest
``capacity`` ids are kept, so a flood of cancels cannot grow it.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

CANCEL_TTL_S = 120.0
"""How long a cancelled id is remembered: twice the coordinator's default locate wait."""
CANCEL_CAPACITY = 10_000
"""At most this many cancelled ids are remembered (the newest)."""


class CanceledIds:
    """A set of request ids that forgets each one ``ttl_s`` after it was added; not thread-safe."""

    def __init__(
        self,
        *,
        ttl_s: float = CANCEL_TTL_S,
        capacity: int = CANCEL_CAPACITY,
        clock: Callable[[], float],
    ) -> None:
        if ttl_s <= 0 or capacity < 1:
            raise ValueError("ttl_s must be positive and capacity at least 1")
        self._ttl_s = ttl_s
        self._capacity = capacity
        self._clock = clock
        self._added: OrderedDict[str, float] = OrderedDict()
        """Id → when it was cancelled, oldest first."""

    def add(self, request_id: str) -> None:
        """Remember that ``request_id`` was cancelled (again: its memory starts over)."""
        self._added[request_id] = self._clock()
        self._added.move_to_end(request_id)
        self._forget()

    def __contains__(self, request_id: object) -> bool:
        self._forget()
        return request_id in self._added

    def __len__(self) -> int:
        self._forget()
        return len(self._added)

    def _forget(self) -> None:
        horizon = self._clock() - self._ttl_s
        while self._added:
            oldest, added = next(iter(self._added.items()))
            if added > horizon and len(self._added) <= self._capacity:
                return
            del self._added[oldest]
