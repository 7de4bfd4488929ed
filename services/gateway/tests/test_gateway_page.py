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

from gateway.adapters.service import server_config
from gateway.app import create_app
from gateway.config import GatewaySettings
from shared.memory_bus import InMemoryBus
from shared.messages import ErrorCode, ErrorInfo, NavOutcome, NavResult, RequestStage

from .conftest import progress
from .test_gateway_history import submit_over_zenoh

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
SILENT = "The robot has not reported for 10 s: it may be stuck, or its link may be down"
RAW_FAILURE = (
    "Could not reach the sofa: the goal is inside an obstacle (Nav2 error 206 GOAL_OCCUPIED) — "
    "failed to plan: the goal is 0.18 m from the robot bot1, within the robot radius 0.22 m"
)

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


def test_the_page_follows_the_robot_and_each_card_its_own_robot(
    bus: InMemoryBus, coordinator, screenshots
) -> None:
    """History on load, another client's request live, a reload mid-drive, stuck shown as it
    happens, a Cancel that stops its own robot after the picker moved, a failure in plain words."""
    from playwright.sync_api import expect, sync_playwright

    submit_over_zenoh(coordinator, "Reach the door", "done-1")  # the script runs to the end
    coordinator.hold = True
    submit_over_zenoh(coordinator, "Reach the mailbox", "drive-1")
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    settings = GatewaySettings(port=port, event_check_s=0.5, log_level="WARNING")
    with sync_playwright() as p, serving(bus, settings, port):
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(f"http://127.0.0.1:{port}/")
            bot1 = page.locator('ol[data-robot="bot1"]')
            cards = bot1.locator("li.robot")
            # The history, oldest first: the finished request, then the one driving.
            expect(cards).to_have_count(2, timeout=15_000)
            expect(bot1.locator("li.user")).to_have_text(["Reach the door", "Reach the mailbox"])
            expect(cards.first.locator(".result")).to_have_text("Arrived.")
            drive = cards.last
            expect(drive.locator("button.danger")).to_be_visible()
            expect(page.locator("#connection")).to_have_class("pill pill-on", timeout=15_000)

            # Progress, a recovery and a silence as they happen.
            coordinator.emit("drive-1", RequestStage.NAVIGATING, "Navigating to the mailbox")
            expect(drive.locator(".status-text")).to_have_text("Navigating to the mailbox")
            coordinator.emit("drive-1", RequestStage.NAVIGATING, "On the way", progress=progress(3))
            expect(drive.locator(".status-text")).to_have_text("3.0 m to go · about 12 s")
            expect(drive.locator(".note")).to_be_hidden()
            coordinator.emit(
                "drive-1", RequestStage.NAVIGATING, "Stuck", progress=progress(3, recoveries=1)
            )
            expect(drive.locator(".note")).to_have_text(
                "Stuck: trying to free itself (recovery 1)."
            )
            coordinator.emit("drive-1", RequestStage.NAVIGATING, SILENT)
            expect(drive.locator(".note")).to_have_text(SILENT)
            coordinator.emit(
                "drive-1", RequestStage.NAVIGATING, "Again", progress=progress(2.5, recoveries=1)
            )
            expect(drive.locator(".note")).to_be_hidden()
            expect(drive.locator(".status-text")).to_have_text("2.5 m to go · about 10 s")

            # Another client's request shows up live (the one driving ends first).
            coordinator.emit("drive-1", RequestStage.SUCCEEDED, "Arrived at the mailbox")
            expect(drive.locator(".result")).to_have_text("Arrived.")
            submit_over_zenoh(coordinator, "Reach the chair", "drive-2")
            expect(cards).to_have_count(3)
            expect(bot1.locator("li.user.elsewhere").last).to_have_text("Reach the chair")
            coordinator.emit("drive-2", RequestStage.NAVIGATING, "On the way", progress=progress(2))

            # A reload mid-drive: the drive is still there, with its Cancel.
            page.reload()
            drive = cards.last
            expect(drive.locator(".status-text")).to_have_text("2.0 m to go · about 8 s")
            expect(drive.locator("button.danger")).to_be_visible()
            expect(page.locator("#connection")).to_have_class("pill pill-on", timeout=15_000)

            # Switch to bot2 and send it a request: bot1's card goes on updating meanwhile.
            page.locator("#robot").select_option("bot2")
            expect(bot1).to_be_hidden()
            bot2 = page.locator('ol[data-robot="bot2"]')
            expect(page.locator("#connection")).to_have_text("connected to bot2", timeout=15_000)
            page.locator("#text").fill("Reach the sofa")
            page.locator("#text").press("Enter")
            other = bot2.locator("li.robot").last
            expect(other.locator(".stage")).to_have_class("stage accepted", timeout=15_000)
            [(bot2_id, _)] = [(i, r) for i, r in coordinator.requests.items() if r.robot == "bot2"]
            coordinator.emit("drive-2", RequestStage.NAVIGATING, "On the way", progress=progress(1))
            page.locator("#robot").select_option("bot1")
            expect(drive.locator(".status-text")).to_have_text("1.0 m to go · about 4 s")
            # Its Cancel stops bot1's request, not bot2's.
            expect(page.locator('#robot option[value="bot1"]')).to_have_text("bot1 (busy)")
            drive.locator("button.danger").click()
            expect(drive.locator(".result")).to_have_text("Canceled")
            expect(page.locator('#robot option[value="bot1"]')).to_have_text("bot1")
            assert not coordinator.requests["drive-2"].active
            assert coordinator.requests[bot2_id].active

            # A failure in plain words, said once.
            page.locator("#robot").select_option("bot2")
            coordinator.emit(
                bot2_id,
                RequestStage.FAILED,
                RAW_FAILURE,
                error=ErrorInfo(code=ErrorCode.NAVIGATION_FAILED, message=RAW_FAILURE),
                result=NavResult(
                    request_id=bot2_id,
                    outcome=NavOutcome.ABORTED,
                    error_code=206,
                    error_msg=RAW_FAILURE.split(" — ")[1],
                ),
            )
            expect(other.locator(".result")).to_have_text(
                "bot1 is already there: the spot is taken."
            )
            expect(other.locator(".hint")).to_have_text("Send another robot, or move bot1 first.")
            expect(other.locator(".status-text")).to_have_text("")
            expect(other.get_by_text(RAW_FAILURE, exact=False)).to_be_hidden()
            page.screenshot(path=str(screenshots / "failed-in-plain-words.png"))
        finally:
            browser.close()


def test_older_requests_come_page_by_page(bus: InMemoryBus, coordinator, screenshots) -> None:
    from playwright.sync_api import expect, sync_playwright

    count = 23  # one page of 20, then 3 older (the last one driving)
    for i in range(count - 1):
        submit_over_zenoh(coordinator, f"Request {i}", f"old-{i}")
    coordinator.hold = True
    submit_over_zenoh(coordinator, f"Request {count - 1}", "driving")
    coordinator.emit("driving", RequestStage.NAVIGATING, "On the way", progress=progress(12.5))
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    settings = GatewaySettings(port=port, log_level="WARNING")
    with sync_playwright() as p, serving(bus, settings, port):
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 390, "height": 844})
            page.goto(f"http://127.0.0.1:{port}/")
            bot1 = page.locator('ol[data-robot="bot1"]')
            expect(bot1.locator("li.robot")).to_have_count(20, timeout=15_000)
            expect(bot1.locator("li.user").first).to_have_text("Request 3")
            expect(bot1.locator("li.user").last).to_have_text(f"Request {count - 1}")
            bot1.get_by_role("button", name="Show older requests").click()
            expect(bot1.locator("li.robot")).to_have_count(count)
            expect(bot1.locator("li.user").first).to_have_text("Request 0")
            expect(bot1.locator("li.user").nth(3)).to_have_text("Request 3")
            expect(bot1.get_by_role("button", name="Show older requests")).to_be_hidden()
            expect(bot1.locator("li.robot").last.locator(".status-text")).to_have_text(
                "12.5 m to go · about 49 s"
            )
            assert page.evaluate("document.documentElement.scrollWidth") <= 390
            bot1.locator("li.robot").last.scroll_into_view_if_needed()
            page.screenshot(path=str(screenshots / "phone-history-and-a-drive.png"))
        finally:
            browser.close()
