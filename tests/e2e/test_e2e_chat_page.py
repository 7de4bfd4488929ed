"""The chat page in headless Chromium, against the whole system on the simulator, two robots.

At desktop width a person sends bot2 a request, then bot1 one and sees it drive, reloads the
page mid-drive and still sees the drive with its Cancel, looks at bot2 driving, switches back
and cancels bot1's request from bot1's card — bot1 stops, bot2 drives on and arrives — and
after another reload both outcomes are still there. At phone width the page shows that
history, and a request drives to its arrival. At both widths, while a robot drives, the page
shows its camera frame with the detected box and label, and its map with the robot, the other
robot, the target, the goal and Nav2's planned path (and at phone width the path driven, after
arrival); for those looks bot1 is put back at its start first.
Screenshots go to ``test-artifacts/screenshots/`` (look at them).
"""

from __future__ import annotations

import json
import shutil
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from shared import keys
from shared.bus import query_model
from shared.messages import Pose2D, SimSetPose, encode
from shared.zenoh_bus import ZenohBus, open_session
from tooling import access
from tooling.procs import free_port
from tooling.stack import Stack
from tooling.wiring import StackConfig

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(420)]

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
DESKTOP = {"width": 1280, "height": 900}
PHONE = {"width": 390, "height": 844}
ROBOTS = ("bot1", "bot2")


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    if CHROMIUM is None:
        pytest.skip("Chromium is not installed (make test installs Debian's chromium as root)")
    log_dir: Path = tmp_path_factory.mktemp("logs-page")
    stack = Stack(
        StackConfig(
            router_port=free_port(),
            gateway_port=free_port(),
            vlm_server_port=free_port(),
            log_dir=log_dir,
            robots=ROBOTS,  # the launcher starts them side by side
            # Slow enough that a reload and two switches fit in bot1's drive (~20 s).
            env={"LANGNAV_SIM_SPEED": "1"},
        )
    )
    stack.start(timeout=120)
    yield stack
    stack.stop()


@pytest.fixture(scope="module")
def browser(stack: Stack) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


def history(stack: Stack, robot: str) -> list[dict[str, Any]]:
    """The robot's requests as the REST API pages them, newest first."""
    url = f"{stack.config.gateway_url}/api/v1/robots/{robot}/requests?limit=10"
    with urllib.request.urlopen(url, timeout=10) as response:
        records: list[dict[str, Any]] = json.load(response)["records"]
    return records


def put_back(stack: Stack, robot: str) -> None:
    """Place ``robot`` at the world's start, 5 m from the mailbox (the simulator's queryable):
    a drive long enough to look at."""
    with open_session(stack.session_settings(access.TOOLS)) as session:
        bus = ZenohBus(session)
        query_model(
            bus,
            keys.sim_pose(robot),
            Pose2D,
            encode(SimSetPose(pose=Pose2D(x=0.07, y=-0.05))),
            timeout=10.0,
            service="sim_robot",
        )
        bus.close()


def sees_the_robot(page: Any, label: str) -> None:
    """Check the camera frame with the detected box and label, and the map with the robot, the
    other robot, the target and the goal, as a person would see them."""
    from playwright.sync_api import expect

    frame = page.locator("#camera-frame")
    expect(frame).to_have_class("camera-frame has-frame", timeout=15_000)
    # Bounded wait: each new frame's blob is decoded after its src is set.
    page.wait_for_function(
        "() => { const i = document.getElementById('camera-image');"
        " return i.complete && i.naturalWidth > 0; }",
        timeout=15_000,
    )
    box = frame.locator(".camera-box")
    expect(box).to_be_visible(timeout=15_000)
    expect(box.locator("text")).to_contain_text(label)
    width, height = box.locator("rect").first.evaluate(
        "r => [r.getBoundingClientRect().width, r.getBoundingClientRect().height]"
    )
    assert width > 4 and height > 4, (width, height)
    the_map = page.locator("#map")
    for mark in ("map-grid", "map-robot", "map-other", "map-target", "map-goal"):
        expect(the_map.locator(f".{mark}")).to_be_visible(timeout=15_000)


def test_desktop_follow_reload_switch_and_cancel_the_right_robot(
    stack: Stack, browser: Any, screenshots: Path
) -> None:
    from playwright.sync_api import expect

    page = browser.new_page(viewport=DESKTOP)
    page.goto(stack.config.gateway_url + "/")
    expect(page.locator("#robot")).to_have_value("bot1", timeout=15_000)
    expect(page.locator("#connection")).to_have_class("pill pill-on", timeout=15_000)
    bot1 = page.locator('ol[data-robot="bot1"]')
    bot2 = page.locator('ol[data-robot="bot2"]')

    # bot2 first: it drives while everything below happens.
    page.locator("#robot").select_option("bot2")
    expect(page.locator("#connection")).to_have_text("connected to bot2", timeout=15_000)
    page.locator("#text").fill("Reach the person")
    page.locator("#text").press("Enter")
    other = bot2.locator("li.robot").last
    expect(other.locator(".stage")).not_to_have_text("Sending", timeout=15_000)

    page.locator("#robot").select_option("bot1")
    expect(bot2).to_be_hidden()
    expect(page.locator("#connection")).to_have_text("connected to bot1", timeout=15_000)
    page.locator("#text").fill("Reach the mailbox")
    page.locator("#send").click()
    drive = bot1.locator("li.robot").last
    expect(bot1.locator("li.user").last).to_have_text("Reach the mailbox")
    expect(drive.locator(".reply")).to_contain_text("mailbox", timeout=60_000)
    expect(drive.locator(".status-text")).to_contain_text("m to go", timeout=60_000)
    page.screenshot(path=str(screenshots / "1-bot1-driving.png"))

    # A reload mid-drive: the drive is still there, following on, with its Cancel.
    page.reload()
    expect(bot1.locator("li.user").last).to_have_text("Reach the mailbox", timeout=15_000)
    expect(drive.locator(".stage")).to_have_class("stage navigating", timeout=15_000)
    expect(drive.locator("button.danger")).to_be_visible()
    expect(page.locator("#connection")).to_have_class("pill pill-on", timeout=15_000)

    # A look at bot2, then back to bot1, whose Cancel stops bot1 and only bot1.
    page.locator("#robot").select_option("bot2")
    expect(other.locator(".stage")).to_have_class("stage navigating", timeout=15_000)
    page.screenshot(path=str(screenshots / "2-bot2-driving.png"))
    page.locator("#robot").select_option("bot1")
    expect(drive.locator(".stage")).to_have_class("stage navigating")
    drive.locator("button.danger").click()
    expect(drive.locator(".result")).to_contain_text("Canceled", timeout=30_000)
    page.screenshot(path=str(screenshots / "3-bot1-canceled.png"))
    [bot2_request] = history(stack, "bot2")
    assert bot2_request["stage"] not in ("canceled", "failed"), bot2_request

    # bot2 drove on meanwhile, its card following it while hidden.
    page.locator("#robot").select_option("bot2")
    # Its arrival, in the words of the arrival check ("I'm at the person.").
    expect(other.locator(".result")).to_have_class("result succeeded", timeout=150_000)
    expect(other.locator(".result")).to_contain_text("person")
    page.screenshot(path=str(screenshots / "4-bot2-arrived.png"))

    # Another reload: each robot's outcome is still on its page.
    page.reload()
    arrived = bot2.locator("li.robot .result").last
    expect(arrived).to_have_class("result succeeded", timeout=15_000)
    page.locator("#robot").select_option("bot1")
    expect(bot1.locator("li.robot .result").last).to_contain_text("Canceled", timeout=15_000)
    assert [r["stage"] for r in history(stack, "bot1")] == ["canceled"]
    assert [r["stage"] for r in history(stack, "bot2")] == ["succeeded"]
    page.close()


def test_phone_width_shows_the_history_and_a_drive_to_the_end(
    stack: Stack, browser: Any, screenshots: Path
) -> None:
    from playwright.sync_api import expect

    put_back(stack, "bot1")
    page = browser.new_page(viewport=PHONE, is_mobile=True, has_touch=True)
    page.goto(stack.config.gateway_url + "/")
    expect(page.locator("#connection")).to_have_class("pill pill-on", timeout=15_000)
    bot1 = page.locator('ol[data-robot="bot1"]')
    expect(bot1.locator("li.robot")).to_have_count(len(history(stack, "bot1")), timeout=15_000)

    page.locator("#text").fill("Reach the mailbox")
    page.locator("#send").tap()
    card = bot1.locator("li.robot").last
    expect(card.locator(".status-text")).to_contain_text("m to go", timeout=60_000)
    sees_the_robot(page, "mailbox")
    # Nav2's global path, while it drives.
    expect(page.locator("#map .map-plan")).to_be_visible(timeout=15_000)
    page.screenshot(path=str(screenshots / "1-phone-driving.png"))
    expect(card.locator(".result")).to_have_class("result succeeded", timeout=150_000)
    # The path it drove stays on the map.
    expect(page.locator("#map .map-trail")).to_be_visible(timeout=5_000)
    # Nothing wider than the phone: no sideways scrolling.
    assert page.evaluate("document.documentElement.scrollWidth") <= PHONE["width"]
    page.screenshot(path=str(screenshots / "2-phone-arrived.png"))
    page.close()


def test_desktop_shows_the_camera_box_and_the_map_while_driving(
    stack: Stack, browser: Any, screenshots: Path
) -> None:
    from playwright.sync_api import expect

    put_back(stack, "bot1")
    page = browser.new_page(viewport=DESKTOP)
    page.goto(stack.config.gateway_url + "/")
    expect(page.locator("#connection")).to_have_class("pill pill-on", timeout=15_000)
    bot1 = page.locator('ol[data-robot="bot1"]')
    page.locator("#text").fill("Reach the mailbox")
    page.locator("#text").press("Enter")
    card = bot1.locator("li.robot").last
    expect(card.locator(".status-text")).to_contain_text("m to go", timeout=60_000)
    sees_the_robot(page, "mailbox")
    expect(page.locator("#map .map-plan")).to_be_visible(timeout=15_000)
    page.screenshot(path=str(screenshots / "desktop-driving.png"))
    card.locator("button.danger").click()
    expect(card.locator(".result")).to_contain_text("Canceled", timeout=30_000)
    page.close()
