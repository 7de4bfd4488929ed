"""The bounded memory of cancelled request ids."""

from __future__ import annotations

import pytest

from vlm.cancels import CanceledIds


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_an_id_is_remembered_until_its_ttl_passes() -> None:
    clock = Clock()
    ids = CanceledIds(ttl_s=10.0, capacity=100, clock=clock)
    ids.add("r1")
    clock.now += 9.9
    assert "r1" in ids and "r2" not in ids
    clock.now += 0.2
    assert "r1" not in ids and len(ids) == 0


def test_cancelling_again_starts_the_memory_over() -> None:
    clock = Clock()
    ids = CanceledIds(ttl_s=10.0, capacity=100, clock=clock)
    ids.add("r1")
    clock.now += 5.0
    ids.add("r2")
    clock.now += 4.0
    ids.add("r1")
    clock.now += 5.5
    assert "r1" in ids and "r2" in ids
    clock.now += 1.0  # r2's ten seconds are up, r1's second ones are not
    assert "r1" in ids and "r2" not in ids


def test_a_flood_keeps_only_the_newest_ids() -> None:
    ids = CanceledIds(ttl_s=3600.0, capacity=50, clock=Clock())
    for n in range(10_000):
        ids.add(f"r{n}")
    assert len(ids) == 50
    assert "r9999" in ids and "r9950" in ids and "r9949" not in ids


@pytest.mark.parametrize(("ttl_s", "capacity"), [(0.0, 10), (-1.0, 10), (10.0, 0)])
def test_bounds_must_be_real(ttl_s: float, capacity: int) -> None:
    with pytest.raises(ValueError, match="ttl_s must be positive"):
        CanceledIds(ttl_s=ttl_s, capacity=capacity, clock=Clock())
