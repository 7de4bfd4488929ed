"""The API docs work offline (every asset served by the gateway) and the chat page's welcome."""

from __future__ import annotations

import re
import socket
from collections.abc import Callable

import pytest
from fastapi.testclient import TestClient

from gateway.config import GatewaySettings
from shared.memory_bus import InMemoryBus

from .test_gateway_page import CHROMIUM, CHROMIUM_ARGS, serving

ASSET = re.compile(r"""(?:src|href|spec-url)\s*=\s*["']([^"']+)["']|url\s*:\s*['"]([^'"]+)['"]""")
REDOCLY_BADGE = "https://cdn.redoc.ly/redoc/logo-mini.svg"


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_the_docs_pages_load_every_asset_from_the_gateway_itself(
    make_client: Callable[[GatewaySettings], TestClient], page: str
) -> None:
    # Keys configured: the docs and their assets stay open (the spec documents the key).
    client = make_client(GatewaySettings(api_key="docs-key-1"))
    response = client.get(page)
    assert response.status_code == 200
    urls = [a or b for a, b in ASSET.findall(response.text)]
    scripts = [u for u in urls if u.endswith(".js")]
    assert scripts, f"{page} names no script"
    assert "/openapi.json" in urls
    for url in urls:
        assert url.startswith("/") and not url.startswith("//"), f"{page} loads {url} from afar"
        asset = client.get(url)
        assert asset.status_code == 200, url
        assert len(asset.content) > 1000, url
    assert not re.search(r"https?://", response.text.split("<body>", 1)[-1].split("</body>")[0])


def test_the_welcome_suggests_the_configured_requests_escaped(
    make_client: Callable[[GatewaySettings], TestClient],
) -> None:
    examples = ["Reach the chair", "I want <b>to</b> sit"]
    page = make_client(GatewaySettings(example_requests=examples)).get("/").text
    assert (
        "Tell the robot where to go in your own words, for example <q>Reach the chair</q> or "
        "<q>I want &lt;b&gt;to&lt;/b&gt; sit</q>." in page
    )
    plain = make_client(GatewaySettings()).get("/").text
    assert "for example" not in plain and "mailbox" not in plain


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed")
def test_the_docs_render_in_chromium_with_every_other_host_cut_off(bus: InMemoryBus) -> None:
    from playwright.sync_api import Route, expect, sync_playwright

    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    origin = f"http://127.0.0.1:{port}"
    refused: list[str] = []

    def offline(route: Route) -> None:
        if route.request.url.startswith(origin + "/"):
            route.continue_()
        else:
            refused.append(route.request.url)
            route.abort()

    with (
        sync_playwright() as p,
        serving(bus, GatewaySettings(port=port, log_level="WARNING"), port),
    ):
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            page.route("**/*", offline)
            page.goto(f"{origin}/docs")
            expect(page.locator(".swagger-ui .info .title")).to_contain_text(
                "langnav gateway", timeout=15_000
            )
            expect(page.locator(".opblock-summary-path").first).to_be_visible()
            page.goto(f"{origin}/redoc")
            expect(page.locator("h1").first).to_contain_text("langnav gateway", timeout=15_000)
            expect(page.get_by_text("/api/v1/robots").first).to_be_attached()
        finally:
            browser.close()
    # ReDoc's "by Redocly" badge is the one outside URL; it removes the badge when it fails.
    assert set(refused) <= {REDOCLY_BADGE}
