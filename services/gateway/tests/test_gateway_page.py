"""The chat page in headless Chromium against a real uvicorn gateway with an API key.

The page must ask for the key, send it as the socket's first frame (never in a URL), and, when
the gateway restarts mid-request, reconnect and resume the request: the events it missed
arrive from the record and the page shows one ending.
"""

from __future__ import annotations

import logging
import shutil
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
import uvicorn

from gateway.__main__ import server_config
from gateway.app import create_app
from gateway.config import GatewaySettings
from shared.bus import InMemoryBus

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# Flags for a closed network: without the background ones Chromium keeps dialling out.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
KEY = "page-key-7f3a9c"

pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="Chromium is not installed (make test installs Debian's chromium)"
)


@contextmanager
def serving(bus: InMemoryBus, settings: GatewaySettings, port: int) -> Iterator[None]:
    """Run the gateway on 127.0.0.1:``port`` with its own server configuration."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", port))
    sock.listen()
    server = uvicorn.Server(server_config(create_app(bus, settings), settings))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        yield
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()
    assert not thread.is_alive()


def test_the_page_keeps_the_key_out_of_urls_and_resumes_after_a_restart(
    bus: InMemoryBus, coordinator, caplog
) -> None:
    from playwright.sync_api import expect, sync_playwright

    caplog.set_level(logging.INFO, logger="gateway.access")
    coordinator.hold = True
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    settings = GatewaySettings(port=port, api_key=KEY, event_check_s=0.5, log_level="WARNING")
    urls: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            page.on("request", lambda request: urls.append(request.url))
            page.on("websocket", lambda ws: urls.append(ws.url))
            with serving(bus, settings, port):
                page.goto(f"http://127.0.0.1:{port}/")
                expect(page.locator("#key-form")).to_be_visible(timeout=15_000)
                page.locator("#api-key").fill(KEY)
                page.locator("#key-form button").click()
                expect(page.locator("#connection")).to_have_class("pill pill-on", timeout=15_000)
                page.locator("#text").fill("Reach the mailbox")
                page.locator("#text").press("Enter")
                card = page.locator("li.robot").last
                expect(card.locator(".stage")).to_have_class("stage accepted", timeout=15_000)
            # The gateway is down; the request goes on and ends meanwhile.
            expect(page.locator("#connection")).not_to_have_class("pill pill-on", timeout=15_000)
            [submission] = coordinator.submissions
            coordinator.run_script(submission.request_id)
            with serving(bus, settings, port):
                expect(card.locator(".result")).to_have_text("Arrived.", timeout=30_000)
                expect(page.locator("#connection")).to_have_class("pill pill-on", timeout=15_000)
                steps = card.locator("details li")
                expect(steps.filter(has_text="Arrived")).to_have_count(1)
                expect(card.locator(".reply")).to_contain_text("mailbox")
        finally:
            browser.close()
    assert len(coordinator.submissions) == 1
    assert any(u.endswith("/api/v1/robots/bot1/chat") for u in urls), urls
    assert not [u for u in urls if KEY in u or "api_key" in u]
    assert KEY not in caplog.text
