"""How fast a study's page shows its overlay plots in a real browser.

Starts ``hypodyn serve`` (embedded, a fresh SQLite database) on a free port, computes a real
study of ``--runs`` runs (pinion torque from 50 to 300 N·m) of ``--points`` mesh frequencies
each, continuation up and down (so each run has 2 × points rows), then opens its page
``/ui/studies/{id}`` ``--repeat`` times in the system Chromium (headless, Playwright), each
time in a fresh browser context (cold: Plotly's 4.8 MB bundle fetched again) and once more in
the same context (warm: from the browser cache). Per load it reads the Navigation Timing
entries and the page's own marks (``body[data-plots-ready]``: when the last overlay finished
drawing, ms from navigation start; ``data-plots-draw-ms``: from the page's start-up code to
then) and prints the medians:

* server: the HTML answer (request start to response end), ms
* DOMContentLoaded and load: ms from navigation start
* plots drawn: ms from navigation start, and after the load event
* draw: the page's own drawing time, ms

    python benchmarks/ui_overlay.py [--runs 6] [--points 40] [--repeat 7]

Needs Debian's chromium (``apt-get install chromium``).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
TIMING = """() => {
  const n = performance.getEntriesByType("navigation")[0];
  return {server: n.responseEnd - n.requestStart, dom: n.domContentLoadedEventEnd,
          load: n.loadEventEnd, ready: Number(document.body.dataset.plotsReady),
          draw: Number(document.body.dataset.plotsDrawMs)};
}"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _seed(url: str, token: str, runs: int, points: int) -> str:
    """Submit the study and wait for it; its id."""
    design = json.loads((ROOT / "solver" / "data" / "reference-design.json").read_text())
    torques = [50.0 + 250.0 * i / max(runs - 1, 1) for i in range(runs)]
    spec = {"name": f"benchmark: {runs} runs x {points} points",
            "mesh": {"kind": "builtin", "model": "multi"},
            "analysis": {"kind": "nltv", "record_cycles": 8,
                         "sweep": {"start_hz": 2000, "stop_hz": 4800, "n": points,
                                   "mode": "continuation", "direction": "both"}},
            "space": {"kind": "list", "parameters": {"operating.pinion_torque": torques}}}
    with httpx.Client(base_url=f"{url}/api/v1", timeout=60.0,
                      headers={"Authorization": f"Bearer {token}"}) as api:
        design_id = api.post("/designs", json=design).json()["id"]
        study_id: str = api.post("/studies", json={"design_id": design_id,
                                                   "spec": spec}).json()["id"]
        started = time.monotonic()
        while (state := api.get(f"/studies/{study_id}").json()["state"]) not in (
                "completed", "failed", "cancelled"):
            time.sleep(1.0)
        print(f"study {state} in {time.monotonic() - started:.0f} s", file=sys.stderr)
        return study_id


def _measure(url: str, token: str, study_id: str, repeat: int) -> dict[str, list[float]]:
    from playwright.sync_api import sync_playwright

    samples: dict[str, list[float]] = {}
    args = ["--disable-dev-shm-usage", "--disable-gpu"]
    if os.geteuid() == 0:
        args.append("--no-sandbox")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=args)

        def signed_in_context() -> Any:
            context = browser.new_context(base_url=url, viewport={"width": 1400, "height": 900})
            page = context.new_page()
            page.goto("/ui/login")
            page.fill("#token", token)
            page.click("#login button[type=submit]")
            page.wait_for_url("**/ui/studies")
            return context, page

        def load(page: Any, kind: str) -> None:
            page.goto(f"/ui/studies/{study_id}")
            page.wait_for_selector("body[data-plots-ready]", timeout=60_000)
            t = page.evaluate(TIMING)
            for name, value in (("server", t["server"]), ("DOMContentLoaded", t["dom"]),
                                ("load", t["load"]), ("plots drawn", t["ready"]),
                                ("plots drawn after load", t["ready"] - t["load"]),
                                ("draw", t["draw"])):
                samples.setdefault(f"{kind} {name}", []).append(value)

        for _ in range(repeat):
            context, page = signed_in_context()
            load(page, "cold")  # the login page loaded no Plotly: the bundle comes now
            load(page, "warm")
            context.close()
        browser.close()
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=6)
    parser.add_argument("--points", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    from service.auth import create_project, create_token
    from service.db.migrations import upgrade_database
    from service.db.session import write_session
    from service.settings import Settings

    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        settings = Settings(data_dir=data, database_url=None, broker_url=None)
        upgrade_database(settings)
        with write_session(settings) as session:
            project = create_project(session=session, name="bench")
            _, token = create_token(session=session, project=project)
        port = _free_port()
        env = {**os.environ, "HYPODYN_DATA_DIR": str(data)}
        for name in ("HYPODYN_DATABASE_URL", "HYPODYN_BROKER_URL"):
            env.pop(name, None)
        server = subprocess.Popen(["hypodyn", "serve", "--port", str(port), "--log-level",
                                   "warning"], env=env, cwd=tmp)
        url = f"http://127.0.0.1:{port}"
        try:
            for _ in range(200):
                try:
                    if httpx.get(f"{url}/health").status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.1)
            study_id = _seed(url, token, args.runs, args.points)
            samples = _measure(url, token, study_id, args.repeat)
        finally:
            server.terminate()
            server.wait(timeout=30)
    print(f"study page of {args.runs} runs x {args.points} points x 2 directions, "
          f"{args.repeat} loads each (median, min-max), ms")
    width = max(len(k) for k in samples)
    for name, values in samples.items():
        print(f"  {name:<{width}}  {statistics.median(values):7.0f}   "
              f"{min(values):6.0f}-{max(values):.0f}")


if __name__ == "__main__":
    main()
