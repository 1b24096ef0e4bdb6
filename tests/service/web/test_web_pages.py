"""The study browser over HTTP (in-process app, SQLite and PostgreSQL): sign-in with a token,
the session cookie and CSRF, project isolation, cancel and resubmit, the pages' content and
the downloads. What a browser sees and does is in tests/browser/."""

from __future__ import annotations

import csv
import hashlib
import io
import re
import struct
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from importlib import resources

import pytest
from fastapi.testclient import TestClient
from markupsafe import escape
from sqlalchemy import select, update

from service.auth import READ_ONLY, create_token, utc
from service.db.models import BrowserSession, Project, Run, Study, Token
from service.db.session import write_session
from service.web.routes import CSRF_REFUSED, READ_ONLY_REFUSED
from tests.kit.api import Api
from tests.kit.databases import add_design, count
from tests.kit.factories import insert_results
from tests.kit.studies import nltv_spec

pytestmark = pytest.mark.integration

CSRF_FIELD = re.compile(r'name="csrf" value="([^"]+)"')


def _escaped(text: str) -> str:
    """``text`` as the pages' templates write it (Jinja2 autoescaping)."""
    return str(escape(text))


def _browser(api: Api) -> TestClient:
    """A cookie-keeping client of the app over HTTPS (the session cookie is Secure)."""
    return TestClient(api.a.app, base_url="https://testserver", follow_redirects=False)


def _csrf(page: str) -> str:
    found = CSRF_FIELD.search(page)
    assert found, "no CSRF field on the page"
    return found.group(1)


def _sign_in(client: TestClient, token: str, next_url: str = "/ui/studies") -> str:
    """Sign in; returns the session's CSRF token (from the page it lands on)."""
    form = client.get("/ui/login")
    answer = client.post("/ui/login", data={"token": token, "csrf": _csrf(form.text),
                                            "next": next_url})
    assert answer.status_code == 303, answer.text
    landed = client.get(answer.headers["location"])
    assert landed.status_code == 200
    return _csrf(landed.text)


@dataclass
class Stored:
    study_id: uuid.UUID
    run_ids: list[uuid.UUID]


@pytest.fixture()
def stored(api: Api) -> Stored:
    """A completed study of project A: runs with DTE p-p peaks of 3 and 4 µm."""
    _, design_id = add_design(api.settings)
    study_id, run_ids = insert_results(api.settings, api.tenant_a.project_id, design_id,
                                       [[1e-6, 2e-6, 3e-6], [2e-6, 4e-6, 1e-6]])
    return Stored(study_id, run_ids)


def _study_of_b(api: Api) -> Stored:
    _, design_id = add_design(api.settings)
    study_id, run_ids = insert_results(api.settings, api.tenant_b.project_id, design_id, [[1e-6]])
    return Stored(study_id, run_ids)


# --------------------------------------------------------------------------------------------
# Sign-in
# --------------------------------------------------------------------------------------------


def test_pages_redirect_to_sign_in_and_back(api: Api) -> None:
    with _browser(api) as client:
        home = client.get("/ui/")
        assert (home.status_code, home.headers["location"]) == (303, "/ui/studies")
        page = client.get("/ui/studies?offset=0")
        assert page.status_code == 303
        assert page.headers["location"] == "/ui/login?next=/ui/studies%3Foffset%3D0"
        assert client.get("/ui/studies/progress.json").status_code == 401
        form = client.get("/ui/login?next=/ui/studies%3Foffset%3D0")
        assert form.status_code == 200
        assert 'name="next" value="/ui/studies?offset=0"' in form.text
        answer = client.post("/ui/login", data={"token": api.tenant_a.token,
                                                "csrf": _csrf(form.text),
                                                "next": "/ui/studies?offset=0"})
        assert (answer.status_code, answer.headers["location"]) == (303, "/ui/studies?offset=0")
        assert client.get("/ui/studies").status_code == 200


def test_the_session_cookie_is_http_only_secure_strict_and_stores_only_a_hash(api: Api) -> None:
    with _browser(api) as client:
        form = client.get("/ui/login")
        answer = client.post("/ui/login", data={"token": api.tenant_a.token,
                                                "csrf": _csrf(form.text)})
        cookie = next(h for h in answer.headers.get_list("set-cookie")
                      if h.startswith("hypodyn_session="))
        attributes = {a.strip().split("=")[0].lower() for a in cookie.split(";")[1:]}
        assert {"httponly", "secure", "samesite", "path", "max-age"} <= attributes
        assert "samesite=strict" in cookie.lower() and "path=/ui" in cookie.lower()
        secret = cookie.split(";")[0].split("=", 1)[1]
    with write_session(api.settings) as session:
        rows = session.scalars(select(BrowserSession)).all()
        assert [r.secret_hash for r in rows] == [hashlib.sha256(secret.encode()).hexdigest()]
        assert secret not in {r.csrf_token for r in rows}


@pytest.mark.parametrize("token", ["", "not-a-token"])
def test_a_wrong_token_is_refused_and_opens_no_session(api: Api, token: str) -> None:
    with _browser(api) as client:
        form = client.get("/ui/login")
        answer = client.post("/ui/login", data={"token": token, "csrf": _csrf(form.text)})
        assert answer.status_code == 401
        assert "that token is not valid (unknown, revoked or expired)" in answer.text
    assert count(api.settings, BrowserSession) == 0


def test_sign_in_without_the_forms_csrf_token_is_refused(api: Api) -> None:
    with _browser(api) as client:
        client.get("/ui/login")  # sets the double-submit cookie
        answer = client.post("/ui/login", data={"token": api.tenant_a.token, "csrf": "forged"})
        assert answer.status_code == 403
        assert _escaped(CSRF_REFUSED) in answer.text
    with TestClient(api.a.app, base_url="https://testserver") as fresh:  # no cookie at all
        form = _csrf(fresh.get("/ui/login").text)
        fresh.cookies.clear()
        assert fresh.post("/ui/login", data={"token": api.tenant_a.token,
                                             "csrf": form}).status_code == 403
    assert count(api.settings, BrowserSession) == 0


@pytest.mark.parametrize("target", ["https://elsewhere.example/", "//elsewhere.example/ui/",
                                    "/api/v1/studies", "/ui\\..\\x"])
def test_sign_in_never_redirects_outside_the_study_browser(api: Api, target: str) -> None:
    with _browser(api) as client:
        form = client.get("/ui/login")
        answer = client.post("/ui/login", data={"token": api.tenant_a.token,
                                                "csrf": _csrf(form.text), "next": target})
        assert answer.headers["location"] == "/ui/studies"


def test_revoking_or_expiring_the_token_ends_its_sessions(api: Api) -> None:
    with _browser(api) as client:
        _sign_in(client, api.tenant_a.token)
        with write_session(api.settings) as session:
            session.execute(update(Token).values(revoked=True))
        assert client.get("/ui/studies").status_code == 303
    with write_session(api.settings) as session:
        owner = session.scalars(select(Project).where(Project.name == "alpha")).one()
        _, clear = create_token(session=session, project=owner,
                                expires_at=datetime.now(UTC) + timedelta(hours=1))
    with _browser(api) as client:
        _sign_in(client, clear)
        with write_session(api.settings) as session:
            session.execute(update(Token).values(expires_at=datetime.now(UTC)
                                                 - timedelta(seconds=1)))
        assert client.get("/ui/studies").status_code == 303


def test_a_session_ends_at_its_expiry(api: Api) -> None:
    with _browser(api) as client:
        _sign_in(client, api.tenant_a.token)
        with write_session(api.settings) as session:
            session.execute(update(BrowserSession).values(
                expires_at=datetime.now(UTC) - timedelta(seconds=1)))
        assert client.get("/ui/studies").status_code == 303


def test_sign_out_needs_the_csrf_token_and_deletes_the_session(api: Api) -> None:
    with _browser(api) as client:
        csrf = _sign_in(client, api.tenant_a.token)
        refused = client.post("/ui/logout", data={"csrf": "forged"})
        assert refused.status_code == 403 and _escaped(CSRF_REFUSED) in refused.text
        assert count(api.settings, BrowserSession) == 1
        answer = client.post("/ui/logout", data={"csrf": csrf})
        assert (answer.status_code, answer.headers["location"]) == (303, "/ui/login")
        assert count(api.settings, BrowserSession) == 0
        assert client.get("/ui/studies").status_code == 303


# --------------------------------------------------------------------------------------------
# Isolation, pages, downloads
# --------------------------------------------------------------------------------------------


def test_another_projects_study_and_run_are_not_found(api: Api, stored: Stored) -> None:
    other = _study_of_b(api)
    with _browser(api) as client:
        _sign_in(client, api.tenant_a.token)
        for url in (f"/ui/studies/{other.study_id}", f"/ui/runs/{other.run_ids[0]}",
                    f"/ui/studies/{other.study_id}/export.csv",
                    f"/ui/studies/{other.study_id}/live.json",
                    f"/ui/runs/{other.run_ids[0]}/tooth-history.json?direction=independent"
                    "&point=0&pair=0", "/ui/studies/not-a-uuid"):
            assert client.get(url).status_code == 404, url
        listing = client.get("/ui/studies").text
        assert str(stored.study_id) in listing and str(other.study_id) not in listing
        progress = client.get(f"/ui/studies/progress.json?ids={stored.study_id},"
                              f"{other.study_id}").json()
        assert list(progress) == [str(stored.study_id)]
        compared = client.get(f"/ui/compare?runs={stored.run_ids[0]},{other.run_ids[0]}")
        assert compared.status_code == 200
        assert f"not found: {other.run_ids[0]}" in compared.text


def test_study_page_shows_runs_parameters_kpis_and_provenance(api: Api, stored: Stored) -> None:
    with _browser(api) as client:
        _sign_in(client, api.tenant_a.token)
        page = client.get(f"/ui/studies/{stored.study_id}")
        assert page.status_code == 200
        assert page.headers["content-security-policy"].startswith("default-src 'self'")
        text = page.text
        assert "<th data-type=\"num\">backlash</th>" in text  # the varied parameter
        for run_id in stored.run_ids:
            assert f'href="/ui/runs/{run_id}"' in text
        # max DTE p-p of each run in µm (the KPI column), and the design hash
        cells = re.findall(r'<td class="num" data-sort="([^"]*)">', text)
        assert "3e-06" in cells and "4e-06" in cells
        with write_session(api.settings) as session:
            design_hash = session.scalars(select(Study)).one().design_id
        assert "design hash (sha256)" in text
        assert str(design_hash) in text
        assert re.search(r'src="/ui/static/vendor/plotly\.min\.js"', text)
        assert not re.search(r'(src|href)="(https?:)?//', text)  # nothing from elsewhere
        live = client.get(f"/ui/studies/{stored.study_id}/live.json").json()
        assert live["state"] == "completed" and live["terminal"] is True
        assert [r["index"] for r in live["plot_data"]["runs"]] == [0, 1]
        assert live["runs_body"].count("<tr data-run=") == 2


def test_run_and_comparison_pages(api: Api, stored: Stored) -> None:
    with _browser(api) as client:
        _sign_in(client, api.tenant_a.token)
        run = client.get(f"/ui/runs/{stored.run_ids[1]}")
        assert run.status_code == 200
        assert "Force on one tooth pair over its engagement" in run.text
        history = client.get(f"/ui/runs/{stored.run_ids[1]}/tooth-history.json",
                             params={"direction": "independent", "point": 0, "pair": 1}).json()
        assert history["pair"] == 1 and len(history["force_n"]) == 50
        assert history["force_n"][0] == pytest.approx(1001.0)
        compared = client.get(f"/ui/compare?runs={stored.run_ids[0]},{stored.run_ids[1]}").text
        differing = re.findall(r'<tr class="differs"><th>([^<]+)</th>', compared)
        assert "backlash" in differing and "max DTE p-p (µm)" in differing
        assert re.findall(r'<tr class="same"><th>([^<]+)</th>', compared)[:1] == ["study"]
        both = client.get(f"/ui/compare?studies={stored.study_id}")
        assert both.status_code == 200
        refused = client.get("/ui/compare")
        assert refused.status_code == 422
        assert "compare takes either runs=ID,ID,… or studies=ID,ID,…" in refused.text
        assert client.get("/ui/compare?runs=nope").status_code == 422


def test_downloads_are_the_apis_exports(api: Api, stored: Stored) -> None:
    with _browser(api) as client:
        _sign_in(client, api.tenant_a.token)
        mine = client.get(f"/ui/studies/{stored.study_id}/export.csv")
        theirs = api.a.get(f"/studies/{stored.study_id}/export.csv")
        assert mine.status_code == theirs.status_code == 200
        assert mine.headers["content-disposition"] == theirs.headers["content-disposition"]

        def rows(text: str) -> list[dict[str, str]]:
            lines = [line for line in text.splitlines() if not line.startswith("#")]
            return list(csv.DictReader(io.StringIO("\n".join(lines))))

        assert rows(mine.text) == rows(theirs.text) and len(rows(mine.text)) == 6
        parquet = client.get(f"/ui/studies/{stored.study_id}/tooth-histories.parquet")
        assert parquet.status_code == 200 and parquet.content[:4] == b"PAR1"


def test_plotly_is_served_from_the_installed_package(api: Api) -> None:
    with _browser(api) as client:
        answer = client.get("/ui/static/vendor/plotly.min.js")
        bundled = resources.files("plotly").joinpath("package_data", "plotly.min.js")
        assert answer.status_code == 200 and answer.content == bundled.read_bytes()
        assert client.get("/ui/static/hypodyn.css").status_code == 200


# --------------------------------------------------------------------------------------------
# Cancel and resubmit
# --------------------------------------------------------------------------------------------


def _queued_study(api: Api) -> uuid.UUID:
    """A study of project A with two queued runs (nothing is sent to a worker)."""
    with write_session(api.settings) as session:
        _, design_id = add_design(api.settings)
        study = Study(project_id=api.tenant_a.project_id, design_id=design_id, name="queued",
                      spec={}, state="queued", n_runs=2)
        session.add(study)
        session.flush()
        session.add_all([Run(study_id=study.id, index=i, parameters={}, state="queued")
                         for i in range(2)])
        return study.id


def test_cancel_needs_csrf_and_a_write_token_then_cancels(api: Api) -> None:
    study_id = _queued_study(api)
    with write_session(api.settings) as session:
        owner = session.scalars(select(Project).where(Project.name == "alpha")).one()
        _, read_only = create_token(session=session, project=owner, scope=READ_ONLY)
    with _browser(api) as client:
        csrf = _sign_in(client, read_only)
        page = client.get(f"/ui/studies/{study_id}").text
        assert 'id="cancel"' not in page  # no button for a read-only token
        refused = client.post(f"/ui/studies/{study_id}/cancel", data={"csrf": csrf})
        assert refused.status_code == 403 and _escaped(READ_ONLY_REFUSED) in refused.text
    with _browser(api) as client:
        csrf = _sign_in(client, api.tenant_a.token)
        assert 'id="cancel"' in client.get(f"/ui/studies/{study_id}").text
        forged = client.post(f"/ui/studies/{study_id}/cancel", data={"csrf": "forged"})
        assert forged.status_code == 403
        with write_session(api.settings) as session:
            assert session.get_one(Study, study_id).cancel_requested is False
        answer = client.post(f"/ui/studies/{study_id}/cancel", data={"csrf": csrf})
        assert answer.status_code == 303
        assert answer.headers["location"] == f"/ui/studies/{study_id}?notice=cancel%20requested"
        assert "cancel requested" in client.get(answer.headers["location"]).text
    with write_session(api.settings) as session:
        assert session.get_one(Study, study_id).cancel_requested is True
        states = session.scalars(select(Run.state).where(Run.study_id == study_id)).all()
        assert states == ["cancelled", "cancelled"]


def test_resubmit_queues_the_failed_runs_again(api: Api) -> None:
    study_id = _queued_study(api)
    with write_session(api.settings) as session:
        session.execute(update(Run).where(Run.study_id == study_id, Run.index == 1)
                        .values(state="failed", error="boom"))
        session.execute(update(Run).where(Run.study_id == study_id, Run.index == 0)
                        .values(state="succeeded"))
        session.execute(update(Study).where(Study.id == study_id).values(state="failed"))
    with _browser(api) as client:
        csrf = _sign_in(client, api.tenant_a.token)
        assert 'id="resubmit"' in client.get(f"/ui/studies/{study_id}").text
        answer = client.post(f"/ui/studies/{study_id}/resubmit", data={"csrf": csrf})
        assert answer.headers["location"].endswith("?notice=1%20run%20queued%20again")
    with write_session(api.settings) as session:
        assert session.scalars(select(Run.state).where(
            Run.study_id == study_id).order_by(Run.index)).all() == ["succeeded", "queued"]


def test_a_runs_mesh_parameters_are_synthesized_for_its_design_variant(api: Api,
                                                                       stored: Stored) -> None:
    with write_session(api.settings) as session:
        session.execute(update(Study).values(spec=nltv_spec(n_runs=2)))
    with _browser(api) as client:
        _sign_in(client, api.tenant_a.token)
        page = client.get(f"/ui/runs/{stored.run_ids[1]}").text
        assert f'src="/ui/runs/{stored.run_ids[1]}/plots/mesh-parameters.png"' in page
        png = client.get(f"/ui/runs/{stored.run_ids[1]}/plots/mesh-parameters.png")
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
        width, height = struct.unpack(">II", png.content[16:24])
        assert (width, height) == (1100, 800)  # the 11 x 8 in figure at 100 dpi
        with write_session(api.settings) as session:
            session.execute(update(Study).values(spec={**nltv_spec(n_runs=2),
                                                       "mesh": {"kind": "constant"}}))
        assert "plots/mesh-parameters.png" not in client.get(
            f"/ui/runs/{stored.run_ids[1]}").text
        refused = client.get(f"/ui/runs/{stored.run_ids[1]}/plots/mesh-parameters.png")
        assert refused.status_code == 409
        assert _escaped("no mesh parameters: spec.mesh: mesh source 'constant' has no "
                        "roll-angle table") in refused.text


def test_mesh_tables_are_the_runs_own(api: Api, stored: Stored) -> None:
    """A run at another torque gets the mesh synthesized at its torque, as the worker's."""
    from service.studies import mesh_tables

    with write_session(api.settings) as session:
        session.execute(update(Study).values(spec=nltv_spec(n_runs=2)))
    with write_session(api.settings) as session:
        study = session.get_one(Study, stored.study_id)
        base_single, base_multi = mesh_tables(session, study)
        single, multi = mesh_tables(session, study, {"operating.pinion_torque": 150.0})
    assert (single.kind, multi.kind) == ("single", "multi")
    assert multi.pinion_torque == single.pinion_torque == 150.0
    assert base_multi.pinion_torque == base_single.pinion_torque != 150.0
    assert float(multi.force.sum(axis=1).mean()) < float(base_multi.force.sum(axis=1).mean())


def test_signing_in_deletes_expired_sessions(api: Api) -> None:
    with _browser(api) as client:
        _sign_in(client, api.tenant_a.token)
    with write_session(api.settings) as session:
        session.execute(update(BrowserSession).values(
            expires_at=datetime.now(UTC) - timedelta(seconds=1)))
    with _browser(api) as client:
        _sign_in(client, api.tenant_b.token)
    with write_session(api.settings) as session:
        left = session.scalars(select(BrowserSession.expires_at)).one()  # the new one only
        assert utc(left) > datetime.now(UTC)  # type: ignore[operator]


@pytest.mark.parametrize(("base", "warned"), [("http://hypodyn.plant.example", True),
                                             ("http://127.0.0.1:8000", False),
                                             ("http://localhost:8000", False),
                                             ("https://hypodyn.plant.example", False)])
def test_the_login_page_warns_when_a_secure_cookie_cannot_be_kept(api: Api, base: str,
                                                                  warned: bool) -> None:
    with TestClient(api.a.app, base_url=base) as client:
        page = client.get("/ui/login").text
    assert ('id="insecure"' in page) is warned
    if warned:
        assert "this page came over plain HTTP from hypodyn.plant.example" in page
