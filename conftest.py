"""Fixtures for every test folder: a real Zenoh router on a free loopback port, a bus on it,
a service process joined to it, and where browser tests keep their screenshots."""

from __future__ import annotations

import os
import re
import subprocess
from collections.abc import Callable, Iterator, Mapping
from contextlib import AbstractContextManager
from pathlib import Path

import pytest

from shared.settings import ZenohSettings
from shared.zenoh_bus import ZenohBus, open_session
from tooling.procs import free_port, router_process, service_process, token_up


@pytest.fixture(scope="module")
def router() -> Iterator[str]:
    """Yield the endpoint of a ``python -m tooling.router`` on 127.0.0.1, one per test module."""
    with router_process(free_port()) as endpoint:
        yield endpoint


@pytest.fixture
def zenoh_bus(router: str) -> Iterator[ZenohBus]:
    """Yield a ZenohBus on the module's router for one test (closed after it)."""
    with open_session(ZenohSettings(connect=[router])) as session:
        bus = ZenohBus(session)
        try:
            yield bus
        finally:
            bus.close()


ServiceRunner = Callable[..., AbstractContextManager[subprocess.Popen[bytes]]]
"""``run(service, env=None, *, instance="itest", timeout=30.0)``, a context manager."""


@pytest.fixture
def zenoh_service(router: str, zenoh_bus: ZenohBus) -> ServiceRunner:
    """Return how to run ``python -m <service>`` on the module's router as instance ``itest``
    (``LANGNAV_<SERVICE>_INSTANCE``), ready once that instance's token alone is on ``zenoh_bus``."""

    def run(
        service: str,
        env: Mapping[str, str] | None = None,
        *,
        instance: str = "itest",
        timeout: float = 30.0,
    ) -> AbstractContextManager[subprocess.Popen[bytes]]:
        return service_process(
            service,
            router=router,
            env={f"LANGNAV_{service.upper()}_INSTANCE": instance, **(env or {})},
            ready=token_up(zenoh_bus, service, instance, alone=True),
            what=f"the {service} liveliness token",
            timeout=timeout,  # the start-up imports take 10+ s on a loaded machine
        )

    return run


ARTIFACTS = Path(
    os.environ.get("LANGNAV_TEST_ARTIFACTS") or Path(__file__).parent / "test-artifacts"
)
"""Where tests leave what a person looks at after a run (gitignored; CI may upload it)."""


@pytest.fixture
def screenshots(request: pytest.FixtureRequest) -> Path:
    """Return an emptied folder for this test's screenshots under ``test-artifacts/``."""
    folder = ARTIFACTS / "screenshots" / re.sub(r"[^A-Za-z0-9_.-]+", "-", request.node.name)
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.png"):
        old.unlink()
    return folder
