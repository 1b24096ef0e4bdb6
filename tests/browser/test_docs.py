"""The API documentation in a real browser, offline: Swagger UI at /docs lists the operations
(POST /api/v1/studies among them) and opens "Try it out" on the first study example; ReDoc at
/redoc shows the API's title and operations. Every asset comes from the server itself (the
page fixture fails the test on any other request, console error or page error)."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import httpx
import pytest

from tests.browser.conftest import BrowserServer, PageLog, screenshot, wait_until

if TYPE_CHECKING:
    from playwright.sync_api import Page

pytestmark = pytest.mark.e2e

STUDIES_POST = ".opblock-post:has([data-path='/api/v1/studies'])"


def test_swagger_ui_renders_offline_with_the_operations(page: Page, page_log: PageLog,
                                                        browser_server: BrowserServer) -> None:
    page.goto("/docs")
    page.locator(STUDIES_POST).wait_for()
    assert wait_until(page, "document.querySelectorAll('.opblock').length >= 20") is True
    screenshot(page, "docs-swagger")
    assert page.locator(".info .title").inner_text().startswith("hypodyn")
    page.locator(f"{STUDIES_POST} .opblock-summary").click()
    body = page.locator(f"{STUDIES_POST} textarea.body-param__text")
    body.wait_for()
    example = httpx.get(f"{browser_server.url}/openapi.json").json()["paths"][
        "/api/v1/studies"]["post"]["requestBody"]["content"]["application/json"]["examples"]
    assert json.loads(body.input_value()) == example["torque-sweep"]["value"]
    screenshot(page, "docs-swagger-try-studies")
    assets = {u.removeprefix(browser_server.url) for u in page_log.requests}
    assert {"/static/docs/swagger-ui-bundle.js", "/static/docs/swagger-ui.css",
            "/openapi.json"} <= assets


def test_redoc_renders_offline_with_the_title(page: Page, page_log: PageLog,
                                              browser_server: BrowserServer) -> None:
    page.goto("/redoc")
    title = page.locator("h1").first
    title.wait_for()
    assert title.inner_text().startswith("hypodyn")
    page.locator("h2", has_text="Submit a study: a design, a mesh source").first.wait_for()
    screenshot(page, "docs-redoc")
    assets = {u.removeprefix(browser_server.url) for u in page_log.requests}
    assert {"/static/docs/redoc.standalone.js", "/openapi.json"} <= assets


def test_swagger_try_it_out_creates_the_design_example(page: Page,
                                                       browser_server: BrowserServer) -> None:
    """Authorize with the project token, then Execute POST /api/v1/designs as the example
    stands: the live response is 201 with the reference design's name (200 on a rerun)."""
    page.goto("/docs")
    page.locator("button.authorize").first.click()
    dialog = page.locator(".dialog-ux .modal-ux")
    dialog.locator("input").first.fill(browser_server.token)
    dialog.locator("button.authorize").click()
    dialog.locator("button.btn-done").click()
    designs = page.locator(".opblock-post:has([data-path='/api/v1/designs'])").first
    designs.locator(".opblock-summary").click()
    designs.locator("button.execute").click()
    status = designs.locator(".live-responses-table tr.response .response-col_status").first
    status.wait_for()
    assert status.inner_text().strip() in ("201", "200")
    assert '"reference-11x41"' in designs.locator(".live-responses-table").inner_text()
    screenshot(page, "docs-swagger-executed-design")
