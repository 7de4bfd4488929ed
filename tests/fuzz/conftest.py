"""The fuzz tests' budget: a few examples per property in ``pytest``, more for ``make fuzz``.

``LANGNAV_FUZZ_EXAMPLES`` sets the examples each property tries (default
:data:`DEFAULT_EXAMPLES`, which keeps this folder to a few seconds) and scales the per-test
timeout with it. A test module takes the budget as ``FUZZ = settings.get_profile(...)`` and
decorates its properties with ``@FUZZ``; other folders keep hypothesis' defaults (the profile
is registered, never loaded).
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

FUZZ_PROFILE = "langnav-fuzz"
DEFAULT_EXAMPLES = 25


def fuzz_examples() -> int:
    """Return the examples per property LANGNAV_FUZZ_EXAMPLES asks for (a positive integer)."""
    raw = os.environ.get("LANGNAV_FUZZ_EXAMPLES", "").strip()
    if not raw:
        return DEFAULT_EXAMPLES
    if not raw.isdigit() or int(raw) <= 0:
        raise ValueError(f"LANGNAV_FUZZ_EXAMPLES must be a positive integer, not {raw!r}")
    return int(raw)


settings.register_profile(
    FUZZ_PROFILE,
    max_examples=fuzz_examples(),
    # Two shared cores: a slow example is the machine, not the parser (pytest-timeout bounds
    # a real hang).
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Give this folder's tests a timeout that grows with the budget (120 s per 25 examples)."""
    scale = max(1.0, fuzz_examples() / DEFAULT_EXAMPLES)
    if scale == 1.0:
        return
    here = os.path.dirname(__file__)
    timeout = float(config.getini("timeout") or 120) * scale
    for item in items:
        if str(item.path).startswith(here):
            item.add_marker(pytest.mark.timeout(timeout))
