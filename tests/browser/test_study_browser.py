"""The study browser in a real browser (the system Chromium), against a real ``hypodyn serve``
computing a real study: sign in with a token, watch the study's progress change without a
reload, sort and filter its runs, open a run, compare two runs, download the report, cancel a
study. Every page is checked by the ``page`` fixture for staying on the server's origin and
for console and page errors; every page is saved under out/browser/ (look at them)."""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

from tests.browser.conftest import BrowserServer, PageLog, screenshot, wait_until

if TYPE_CHECKING:
    from playwright.sync_api import Page

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
TORQUES = (50.0, 150.0, 300.0)
DAMPING = (0.02, 0.05)
POINTS = 12
#: A study of 6 runs (torque x mesh damping), each a continuation sweep up and down through
#: the mesh resonance (softening jumps at the low torque).
SPEC: dict[str, Any] = {
    "name": "browser: torque x mesh damping",
    "mesh": {"kind": "builtin", "model": "multi"},
    "analysis": {"kind": "nltv", "record_cycles": 8,
                 "sweep": {"start_hz": 2000, "stop_hz": 4800, "n": POINTS,
                           "mode": "continuation", "direction": "both"}},
    "space": {"kind": "grid", "parameters": {"operating.pinion_torque": list(TORQUES),
                                             "damping.mesh_ratio": list(DAMPING)}},
}
N_RUNS = len(TORQUES) * len(DAMPING)
STUDY_TIMEOUT_S = 300.0


@dataclass
class Submitted:
    study_id: str
    design_id: str


def _submit(server: BrowserServer, spec: dict[str, Any]) -> Submitted:
    design = json.loads((ROOT / "solver" / "data" / "reference-design.json").read_text())
    with server.api() as api:
        design_id = api.post("/designs", json=design).json()["id"]
        answer = api.post("/studies", json={"design_id": design_id, "spec": spec})
        assert answer.status_code == 201, answer.text
        return Submitted(answer.json()["id"], design_id)


def _wait(server: BrowserServer, study_id: str, states: tuple[str, ...] = ("completed",)
          ) -> dict[str, Any]:
    deadline = time.monotonic() + STUDY_TIMEOUT_S
    with server.api() as api:
        while True:
            study: dict[str, Any] = api.get(f"/studies/{study_id}").json()
            if study["state"] in states:
                return study
            assert study["state"] not in ("failed", "cancelled"), study
            assert time.monotonic() < deadline, f"study still {study['state']}"
            time.sleep(0.5)


@pytest.fixture(scope="module")
def study(browser_server: BrowserServer) -> Iterator[Submitted]:
    """The module's study, submitted when the first test starts (it computes meanwhile)."""
    yield _submit(browser_server, SPEC)


def _sign_in(page: Page, server: BrowserServer, start: str = "/ui/") -> None:
    page.goto(start)
    page.wait_for_url(re.compile(r"/ui/login\?next="))
    page.fill("#token", server.token)
    page.click("#login button[type=submit]")
    page.wait_for_url(re.compile(r"/ui/(studies|runs|compare)"))


def _column(page: Page, table: str, header: str) -> int:
    heads = [h.strip() for h in page.locator(f"{table} thead th").all_inner_texts()]
    cleaned = [re.sub(r"\s*[↕▲▼]$", "", h) for h in heads]
    return cleaned.index(header)


def _values(page: Page, table: str, column: int, visible_only: bool = True) -> list[str]:
    rows = page.locator(f"{table} tbody tr" + (":visible" if visible_only else ""))
    return [rows.nth(i).locator("td").nth(column).inner_text().strip()
            for i in range(rows.count())]


def test_sign_in_and_watch_the_progress_change_live(page: Page, page_log: PageLog,
                                                    browser_server: BrowserServer,
                                                    study: Submitted) -> None:
    page_log.allow(r"status of 401 \(Unauthorized\)")  # the wrong token below, on purpose
    page.goto("/ui/studies")
    page.wait_for_url(re.compile(r"/ui/login\?next=/ui/studies$"))
    screenshot(page, "ui-login")
    page.fill("#token", "not-a-token")
    page.click("#login button[type=submit]")
    assert "that token is not valid" in page.locator(".error").inner_text()
    page.fill("#token", browser_server.token)
    page.click("#login button[type=submit]")
    page.wait_for_url(re.compile(r"/ui/studies$"))
    row = page.locator(f"tr[data-study='{study.study_id}']")
    counts = row.locator("[data-points]")
    first = counts.inner_text()
    page.evaluate("window.__notReloaded = true")
    screenshot(page, "ui-studies-running")
    # the page polls: the points count moves on, the study ends, and the page never reloads
    wait_until(page, "([sel, first]) => document.querySelector(sel).textContent !== first",
               STUDY_TIMEOUT_S, arg=[f"tr[data-study='{study.study_id}'] [data-points]", first])
    wait_until(page, "(sel) => document.querySelector(sel).textContent === 'completed'",
               STUDY_TIMEOUT_S, arg=f"tr[data-study='{study.study_id}'] [data-state]")
    assert page.evaluate("window.__notReloaded") is True
    total = N_RUNS * POINTS * 2
    assert counts.inner_text() == f"{total}/{total}"
    assert row.locator("[data-runs]").inner_text() == f"{N_RUNS}/{N_RUNS}"
    screenshot(page, "ui-studies-completed")


def test_study_page_overlays_sorting_and_filtering(page: Page, browser_server: BrowserServer,
                                                   study: Submitted) -> None:
    _wait(browser_server, study.study_id)
    _sign_in(page, browser_server, f"/ui/studies/{study.study_id}")
    page.wait_for_selector("body[data-plots-ready]")
    # four plots, each one line per run and direction (plus the colour bar's trace)
    for metric in ("dte_rms", "dynamic_force_rms", "dynamic_factor", "max_pair_force"):
        lines = page.locator(f"#plot-{metric} .scatterlayer .trace")
        assert lines.count() >= N_RUNS * 2, metric
        title = page.locator(f"#plot-{metric} .gtitle").text_content() or ""
        assert title.startswith(SPEC["name"])
    assert page.locator("#plot-dte_rms .colorbar").count() == 1
    screenshot(page, "ui-study")

    table = "#runs"
    kpi = _column(page, table, "max DTE RMS (µm)")
    page.locator(f"{table} thead th").nth(kpi).click()
    ascending = [float(v) for v in _values(page, table, kpi)]
    assert ascending == sorted(ascending) and len(ascending) == N_RUNS
    page.locator(f"{table} thead th").nth(kpi).click()
    assert [float(v) for v in _values(page, table, kpi)] == sorted(ascending, reverse=True)

    torque = _column(page, table, "operating.pinion_torque")
    page.fill("#run-filter", "operating.pinion_torque>100, damping.mesh_ratio=0.05")
    shown = _values(page, table, torque)
    assert sorted(float(v) for v in shown) == [150.0, 300.0]
    assert page.locator("#runs-shown").inner_text() == "2"
    # the overlays follow the filter: two runs' lines now
    wait_until(page, "() => document.querySelectorAll('#plot-dte_rms .scatterlayer .trace')"
                     ".length < 12")
    screenshot(page, "ui-study-filtered")
    page.fill("#run-filter", "no_such_column>1")
    assert page.locator("#run-filter").evaluate("e => e.validationMessage") == \
        "unknown column 'no_such_column'"
    page.fill("#run-filter", "")
    page.select_option("#color-by", "damping.mesh_ratio")
    wait_until(page, "() => document.querySelector('#plot-dte_rms .colorbar .cbtitle')"
                     ".textContent.includes('damping.mesh_ratio')")


def test_a_run_its_curves_tooth_history_and_mesh(page: Page, browser_server: BrowserServer,
                                                 study: Submitted) -> None:
    _wait(browser_server, study.study_id)
    _sign_in(page, browser_server, f"/ui/studies/{study.study_id}")
    page.locator("#runs tbody tr").first.locator("a").first.click()
    page.wait_for_url(re.compile(r"/ui/runs/"))
    page.wait_for_selector("body[data-plots-ready]")
    assert page.locator("h1").inner_text().startswith("Run 0")
    for metric in ("dte_rms", "dte_peak_to_peak", "separation_fraction"):
        assert page.locator(f"#plot-{metric} .scatterlayer .trace").count() >= 2  # up, down
    assert page.locator("#plot-history .scatterlayer .trace").count() == 2
    first_title = page.locator("#plot-history .gtitle").text_content() or ""
    page.select_option("#history-pick", "5")
    wait_until(page, "(t) => document.querySelector('#plot-history .gtitle').textContent !== t",
               arg=first_title)
    mesh = page.locator("img.figure")
    mesh.scroll_into_view_if_needed()
    wait_until(page, "() => document.querySelector('img.figure').naturalWidth > 0")
    screenshot(page, "ui-run")


def test_compare_two_runs_highlights_what_differs(page: Page, browser_server: BrowserServer,
                                                  study: Submitted) -> None:
    _wait(browser_server, study.study_id)
    _sign_in(page, browser_server, f"/ui/studies/{study.study_id}")
    button = page.locator("#compare-runs-button")
    assert button.is_disabled()
    rows = page.locator("#runs tbody tr")
    rows.nth(0).locator("input[name=pick]").check()
    rows.nth(N_RUNS - 1).locator("input[name=pick]").check()
    button.click()
    page.wait_for_url(re.compile(r"/ui/compare\?runs="))
    page.wait_for_selector("body[data-plots-ready]")
    differing = page.locator("#comparison tr.differs th").all_inner_texts()
    assert "operating.pinion_torque" in differing and "damping.mesh_ratio" in differing
    assert "study" not in differing
    screenshot(page, "ui-compare-runs")
    page.check("#only-differences")
    assert page.locator("#comparison tr.same").first.is_hidden()
    screenshot(page, "ui-compare-runs-differences")


def test_the_report_downloads_as_one_self_contained_file(page: Page, browser_server: BrowserServer,
                                                         study: Submitted, tmp_path: Path) -> None:
    _wait(browser_server, study.study_id)
    _sign_in(page, browser_server, f"/ui/studies/{study.study_id}")
    with page.expect_download() as info:
        page.click("#report-download")
    saved = tmp_path / info.value.suggested_filename
    info.value.save_as(saved)
    assert saved.name == f"hypodyn-study-{study.study_id[:8]}.html"
    html = saved.read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    assert not re.search(r"url\(\s*['\"]?(https?:)?//", html)
    with browser_server.api() as api:
        design_hash = api.get(f"/designs/{study.design_id}").json()["content_hash"]
    assert design_hash in html
    page.goto(f"/ui/studies/{study.study_id}/report")
    page.wait_for_selector("img")
    screenshot(page, "ui-report")


def test_cancel_from_the_study_page(page: Page, browser_server: BrowserServer,
                                    study: Submitted) -> None:
    _wait(browser_server, study.study_id)  # one study at a time on the one embedded worker
    long = {**SPEC, "name": "browser: cancelled",
            "analysis": {**SPEC["analysis"], "sweep": {**SPEC["analysis"]["sweep"], "n": 200}}}
    other = _submit(browser_server, long)
    _sign_in(page, browser_server, f"/ui/studies/{other.study_id}")
    page.click("#cancel")
    page.wait_for_url(re.compile(r"notice=cancel%20requested"))
    assert page.locator(".notice").inner_text() == "cancel requested"
    wait_until(page, "() => document.querySelector('.head [data-state]').textContent"
                     " === 'cancelled'", STUDY_TIMEOUT_S)
    assert page.locator("#cancel").count() == 0
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC",
                        page.locator("[data-finished]").inner_text())
    screenshot(page, "ui-study-cancelled")
    assert _wait(browser_server, other.study_id, ("cancelled",))["state"] == "cancelled"


def test_a_saltelli_study_shows_its_sensitivity_indices(page: Page,
                                                       browser_server: BrowserServer) -> None:
    """The example Saltelli study (48 LTI runs): its page shows the Sobol' bar plot."""
    example = json.loads((ROOT / "docs" / "examples" / "saltelli.json").read_text())
    submitted = _submit(browser_server, example["spec"])
    _wait(browser_server, submitted.study_id)
    _sign_in(page, browser_server, f"/ui/studies/{submitted.study_id}")
    plot = page.locator("#sensitivity img")
    plot.scroll_into_view_if_needed()
    wait_until(page, "() => document.querySelector('#sensitivity img').naturalWidth > 0")
    assert page.locator("#sensitivity h2").inner_text().startswith("Sensitivity of max DTE RMS")
    screenshot(page, "ui-study-sensitivity")
