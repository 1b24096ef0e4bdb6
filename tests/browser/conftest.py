"""The browser-test kit: a real ``hypodyn serve`` driven by the system Chromium through
Playwright (sync API), with every page checked for staying offline and error-free.

Fixtures:

* ``browser_server`` (session): ``hypodyn serve`` in embedded mode on a free port over a fresh
  SQLite database (:func:`tests.kit.servers.embedded_server`), with a project and its token:
  ``.url``, ``.token``, ``.api()`` (an httpx client of ``/api/v1`` with the token), ``.server``
  (the :class:`~tests.kit.servers.Server`: ``tenant()`` makes another project).
* ``browser`` (package: closed after the browser tests): Chromium from :data:`CHROMIUM`
  (Debian's ``chromium`` package; never a downloaded one), headless, ``--no-sandbox`` when
  running as root.
* ``page_log``, ``page``: a fresh browser context and page on the server's origin. Every request
  URL, console message and page error is recorded in ``page_log``; a request to any other
  origin is aborted. At teardown the test fails if a request went anywhere but the server's
  own origin (or ``data:`` / ``blob:``), if there was a console error or an uncaught page
  error (``page_log.allow(pattern)`` accepts console errors a test provokes on purpose), or if
  the server logged a traceback or an ERROR record meanwhile.

:func:`screenshot` saves a full-page PNG under ``out/browser/`` (repository root, not
committed): look at them. :func:`wait_until` polls a JavaScript expression (pages under a
strict Content-Security-Policy refuse ``page.wait_for_function``). The server's CSP is never
bypassed, so a page that breaks it fails here as it would for a user. The tests are ``e2e``;
run them with ``python -m pytest tests/browser``.
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import httpx
import pytest

from tests.e2e.procs import TROUBLE
from tests.kit.databases import Tenant
from tests.kit.servers import Server, embedded_server

if TYPE_CHECKING:
    from playwright.sync_api import (
        Browser,
        ConsoleMessage,
        Page,
        Playwright,
        Request,
        ViewportSize,
    )

# Never download browsers (the system Chromium is used): for any playwright call of this process.
os.environ.setdefault("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")

ROOT = Path(__file__).resolve().parents[2]
#: Where :func:`screenshot` writes (``/out/`` is in .gitignore).
SCREENSHOTS = ROOT / "out" / "browser"
#: The system Chromium (Debian: ``apt-get install chromium chromium-driver``).
CHROMIUM = Path("/usr/bin/chromium")
#: Browser window size, CSS pixels.
VIEWPORT: ViewportSize = {"width": 1280, "height": 900}
#: Bound on every Playwright wait (navigation, selectors), ms.
TIMEOUT_MS = 20_000
#: Schemes a page may load from besides the server's origin (inline data, generated blobs).
LOCAL_SCHEMES = ("data:", "blob:")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


@dataclass
class BrowserServer:
    """A running ``hypodyn serve`` and a project token for it."""

    server: Server
    tenant: Tenant

    @property
    def url(self) -> str:
        """The server's origin, e.g. ``http://127.0.0.1:41234``."""
        return self.server.url

    @property
    def token(self) -> str:
        """A bearer token of the project."""
        return self.tenant.token

    def log_text(self) -> str:
        """Everything the server processes logged so far."""
        services = self.server.services
        return "".join(service.log_text() for service in [*services.stopped, *services.started])

    def api(self) -> httpx.Client:
        """An httpx client of ``<url>/api/v1`` authenticated with the token (close it)."""
        return httpx.Client(base_url=f"{self.url}/api/v1", timeout=30.0,
                            headers={"Authorization": f"Bearer {self.token}"})


@dataclass
class PageLog:
    """What a page did: request URLs, console messages (``type: text``) and page errors."""

    origin: str
    #: Length of the server's log when the page opened: what follows is this test's.
    log_start: int = 0
    requests: list[str] = field(default_factory=list)
    console: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    allowed: list[re.Pattern[str]] = field(default_factory=list)

    def local(self, url: str) -> bool:
        """``url`` is on the server's origin (or a data: / blob: URL)."""
        return url.startswith(LOCAL_SCHEMES) or url == self.origin or url.startswith(
            self.origin + "/")

    def allow(self, pattern: str) -> None:
        """Accept console errors matching the regular expression ``pattern`` (provoked ones)."""
        self.allowed.append(re.compile(pattern))

    def on_request(self, request: Request) -> None:
        self.requests.append(request.url)

    def on_console(self, message: ConsoleMessage) -> None:
        text = f"{message.type}: {message.text} ({message.location.get('url', '')})"
        self.console.append(text)
        if message.type == "error" and not any(p.search(message.text) for p in self.allowed):
            self.console_errors.append(text)

    def on_page_error(self, error: Exception) -> None:
        self.page_errors.append(str(error))

    def problems(self) -> list[str]:
        """Every off-origin request, console error and page error, one line each."""
        return ([f"request left the server's origin: {u}" for u in self.requests
                 if not self.local(u)]
                + [f"console {line}" for line in self.console_errors]
                + [f"page error: {line}" for line in self.page_errors])


def launch_chromium(playwright: Playwright) -> Browser:
    """The system Chromium, headless; fails (never skips) with the install command if absent."""
    if not os.access(CHROMIUM, os.X_OK):
        pytest.fail(f"{CHROMIUM} not found: the browser tests need Debian's Chromium: "
                    "apt-get install chromium chromium-driver", pytrace=False)
    args = ["--disable-dev-shm-usage", "--disable-gpu"]
    if os.geteuid() == 0:  # Chromium refuses to run as root with its sandbox
        args.append("--no-sandbox")
    return playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=args)


def wait_until(page: Page, expression: str, timeout_s: float = TIMEOUT_MS / 1000,
               poll_s: float = 0.1, arg: object = None) -> object:
    """Poll the JavaScript ``expression`` in ``page`` (a function is called with ``arg``)
    until it is truthy; its value.

    Unlike ``page.wait_for_function`` (which compiles the predicate with ``eval`` inside the
    page, refused by a Content-Security-Policy without 'unsafe-eval', as /ui/ sends), each
    poll is a ``page.evaluate`` from outside the page, so the server's CSP stays enforced.
    Fails naming the expression and its last value after ``timeout_s`` seconds."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = page.evaluate(expression, arg)
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"after {timeout_s:g} s, {expression} is still {value!r}")
        time.sleep(poll_s)


def screenshot(page: Page, name: str, *, full_page: bool = True) -> Path:
    """Save a PNG of ``page`` (the whole page, or with ``full_page=False`` the viewport) as
    ``out/browser/<name>.png``; the path."""
    if not _NAME.fullmatch(name):
        raise ValueError(f"screenshot name {name!r}: use letters, digits, '_', '-', '.'")
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=full_page)
    return path


@pytest.fixture(scope="session")
def browser_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[BrowserServer]:
    """``hypodyn serve`` (embedded, its own SQLite) with a project and token, for the session."""
    with embedded_server(tmp_path_factory.mktemp("browser")) as server:
        yield BrowserServer(server, server.tenant())


@pytest.fixture(scope="package")
def browser() -> Iterator[Browser]:
    """The system Chromium, headless, for the browser tests: closed when they are done, since
    Playwright's sync API keeps an asyncio loop running in the main thread while it is open
    (any later ``asyncio.run`` / ``anyio.run`` of the session would fail)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = launch_chromium(playwright)
        yield launched
        launched.close()


@pytest.fixture()
def page_log(browser_server: BrowserServer) -> PageLog:
    """The record of the test's page (see :class:`PageLog`)."""
    return PageLog(origin=browser_server.url, log_start=len(browser_server.log_text()))


@pytest.fixture()
def page(browser: Browser, browser_server: BrowserServer, page_log: PageLog) -> Iterator[Page]:
    """A page in a fresh context (no cookies) with ``base_url`` the server; checked at
    teardown: no request off the server's origin, no console error, no page error, and no
    traceback or ERROR record in the server's log while it was open."""
    context = browser.new_context(base_url=browser_server.url, viewport=VIEWPORT,
                                  accept_downloads=True)
    context.set_default_timeout(TIMEOUT_MS)
    context.on("request", page_log.on_request)
    # anything for another origin is aborted here, so nothing leaves the machine
    context.route(lambda url: not page_log.local(url), lambda route: route.abort())
    new = context.new_page()
    new.on("console", page_log.on_console)
    new.on("pageerror", page_log.on_page_error)
    try:
        yield new
    finally:
        context.close()
    problems = page_log.problems()
    logged = browser_server.log_text()[page_log.log_start:]
    trouble = TROUBLE.search(logged)
    if trouble is not None:
        problems.append("the server logged trouble:\n" + logged[trouble.start():][:3000])
    assert not problems, "the page was not offline and error-free:\n  " + "\n  ".join(problems)
