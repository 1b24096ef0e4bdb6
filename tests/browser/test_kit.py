"""The browser kit's own rules, without a browser: what counts as the server's origin, what
fails a page, the screenshot names, and the failure (not a skip) when Chromium is missing."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.browser import conftest as kit

pytestmark = pytest.mark.unit

ORIGIN = "http://127.0.0.1:8123"


@pytest.mark.parametrize(("url", "local"), [
    (f"{ORIGIN}/docs", True), (ORIGIN, True), ("data:image/png;base64,AAAA", True),
    (f"blob:{ORIGIN}/5f0c", True), ("http://127.0.0.1:8124/docs", False),
    ("http://127.0.0.1:8123.example.com/x", False), ("https://cdn.redoc.ly/logo.svg", False),
    ("http://localhost:8123/docs", False)])
def test_only_the_servers_own_origin_and_inline_urls_are_local(url: str, local: bool) -> None:
    assert kit.PageLog(origin=ORIGIN).local(url) is local


def test_problems_name_each_foreign_request_console_error_and_page_error() -> None:
    log = kit.PageLog(origin=ORIGIN)
    log.requests += [f"{ORIGIN}/docs", "https://fonts.googleapis.com/css?family=Roboto"]
    log.console_errors.append("error: Uncaught TypeError (http://127.0.0.1:8123/x.js)")
    log.page_errors.append("ReferenceError: Plotly is not defined")
    assert log.problems() == [
        "request left the server's origin: https://fonts.googleapis.com/css?family=Roboto",
        "console error: Uncaught TypeError (http://127.0.0.1:8123/x.js)",
        "page error: ReferenceError: Plotly is not defined"]


def test_screenshot_names_are_plain_file_names() -> None:
    for bad in ("../escape", "a/b", "", ".hidden", "name with space"):
        with pytest.raises(ValueError, match="screenshot name"):
            kit.screenshot(None, bad)  # type: ignore[arg-type]


def test_a_missing_chromium_fails_with_the_install_command(monkeypatch: pytest.MonkeyPatch,
                                                           tmp_path: Path) -> None:
    monkeypatch.setattr(kit, "CHROMIUM", tmp_path / "chromium")
    with pytest.raises(pytest.fail.Exception) as failed:
        kit.launch_chromium(None)  # type: ignore[arg-type]
    assert str(failed.value) == (f"{tmp_path / 'chromium'} not found: the browser tests need "
                                 "Debian's Chromium: apt-get install chromium chromium-driver")


class _Page:
    """Answers ``evaluate`` with the values given, then the last one forever."""

    def __init__(self, *values: object) -> None:
        self.values = list(values)
        self.asked: list[str] = []
        self.args: list[object] = []

    def evaluate(self, expression: str, arg: object = None) -> object:
        self.asked.append(expression)
        self.args.append(arg)
        return self.values.pop(0) if len(self.values) > 1 else self.values[0]


def test_wait_until_polls_until_truthy_and_fails_naming_the_last_value() -> None:
    page = _Page(0, None, 3)
    assert kit.wait_until(page, "n()", timeout_s=5.0, poll_s=0.0) == 3  # type: ignore[arg-type]
    assert page.asked == ["n()"] * 3 and page.args == [None] * 3
    page = _Page(1)
    kit.wait_until(page, "(s) => s", arg="#x")  # type: ignore[arg-type]
    assert page.args == ["#x"]
    with pytest.raises(AssertionError, match=r"after 0.05 s, ready\(\) is still False"):
        kit.wait_until(_Page(False), "ready()", timeout_s=0.05, poll_s=0.01)  # type: ignore[arg-type]
