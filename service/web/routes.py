"""The study browser's routes under ``/ui/``: sign-in, studies, a study, a run, comparison,
report, downloads, cancel and resubmit; its assets under ``/ui/static/``.

Server-rendered (Jinja2); the plots are drawn in the browser by Plotly from data embedded in
the page, with Plotly's own bundled ``plotly.min.js`` served from the installed ``plotly``
package, so nothing is loaded from outside the server. Pages answer 404 for another project's
study or run, like the API; a page without a session redirects to ``/ui/login``.
"""

from __future__ import annotations

import uuid
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import quote

from fastapi import APIRouter, BackgroundTasks, Depends, FastAPI, Form, Query, Request, status
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from sqlalchemy.orm import Session

from service import repository
from service.api.authgate import authenticate_token
from service.api.deps import SessionDep, SettingsDep
from service.api.routes.results import png_response, report_filename
from service.api.routes.sensitivity import sensitivity_png_of
from service.db.models import Design, Study
from service.export import MEDIA_TYPES, study_points_file, study_tooth_histories_file
from service.kpis import KPI_COLUMNS
from service.lifecycle import cancel_study, resubmit_failed
from service.outbox import dispatch_pending
from service.plots import mesh_parameters_figure, run_subtitle
from service.settings import Settings
from service.studies import mesh_tables
from service.study_report import render_study_report
from service.web import pages
from service.web.sessions import (
    COOKIE,
    COOKIE_PATH,
    LOGIN_CSRF_COOKIE,
    LOGIN_CSRF_MAX_AGE_S,
    SignedIn,
    close_session,
    find_session,
    new_secret,
    open_session,
    prune_sessions,
    same_token,
)
from solver.errors import SolverInputError
from solver.vocabulary import ExportFormat

PREFIX = "/ui"
HERE = Path(__file__).parent
templates = Jinja2Templates(directory=HERE / "templates")
#: Studies per page of the list.
STUDIES_PER_PAGE = 50
#: The pages' only external asset, served from the ``plotly`` package.
PLOTLY_PATH = f"{PREFIX}/static/vendor/plotly.min.js"
#: Headers of every page: not cached (they show live state), nothing loaded from elsewhere
#: (Plotly sets inline styles, hence 'unsafe-inline' for styles only), no framing.
PAGE_HEADERS = {
    "Cache-Control": "no-store",
    "Content-Security-Policy": "default-src 'self'; script-src 'self'; style-src 'self' "
                               "'unsafe-inline'; img-src 'self' data: blob:; connect-src 'self'; "
                               "form-action 'self'; frame-ancestors 'none'; base-uri 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
}
#: The report is one self-contained file: inline styles and data: images, nothing else.
REPORT_CSP = ("default-src 'none'; style-src 'unsafe-inline'; img-src data:; "
              "frame-ancestors 'none'; base-uri 'none'")
CSRF_REFUSED = "the form's CSRF token is missing or wrong: reload the page and try again"
READ_ONLY_REFUSED = "this token is read-only: sign in with a read-write token to change studies"


class SignInRequired(Exception):
    """Raised by :func:`signed_in` when a request has no live browser session."""

    def __init__(self, next_url: str) -> None:
        self.next_url = next_url


class PageError(Exception):
    """An error page: status code and a one-line message."""

    def __init__(self, status_code: int, message: str) -> None:
        self.status_code = status_code
        self.message = message


def signed_in(request: Request, session: SessionDep) -> SignedIn:
    """The request's browser session, or :class:`SignInRequired`."""
    found = find_session(session=session, secret=request.cookies.get(COOKIE, ""))
    if found is None:
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        raise SignInRequired(target)
    return found


SignedInDep = Annotated[SignedIn, Depends(signed_in)]


def _safe_next(next_url: str | None) -> str:
    """A post-login target inside the study browser (no open redirect)."""
    if next_url and next_url.startswith(PREFIX + "/") and not next_url.startswith("//") \
            and "\\" not in next_url and "://" not in next_url:
        return next_url
    return f"{PREFIX}/studies"


def render(request: Request, name: str, context: dict[str, Any],
           status_code: int = status.HTTP_200_OK) -> HTMLResponse:
    """A page from its template, with what every page needs (the session, the asset URLs)."""
    me: SignedIn | None = context.get("me")
    base = {"plotly_js": PLOTLY_PATH, "me": me, "csrf": me.csrf_token if me else "",
            "kpi_columns": KPI_COLUMNS}
    response = templates.TemplateResponse(request, name, {**base, **context},
                                          status_code=status_code)
    response.headers.update(PAGE_HEADERS)
    return response


def _uuid(value: str, what: str) -> uuid.UUID:
    try:
        return uuid.UUID(value)
    except ValueError:
        raise PageError(status.HTTP_404_NOT_FOUND, f"{what} not found") from None


def _ids(text: str, what: str) -> list[uuid.UUID]:
    parts = [p.strip() for p in text.replace(" ", ",").split(",") if p.strip()]
    ids = []
    for p in parts:
        try:
            ids.append(uuid.UUID(p))
        except ValueError:
            raise PageError(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            f"{what}: {p!r} is not a {what[:-1]} id") from None
    return ids


router = APIRouter(prefix=PREFIX, include_in_schema=False)


@router.get("/")
def home() -> RedirectResponse:
    return RedirectResponse(f"{PREFIX}/studies", status.HTTP_303_SEE_OTHER)


# --------------------------------------------------------------------------------------------
# Sign-in
# --------------------------------------------------------------------------------------------


#: Hosts a browser treats as secure over plain HTTP (it keeps a Secure cookie from them).
LOOPBACK_HOSTS = frozenset({"localhost", "127.0.0.1", "[::1]", "::1"})
INSECURE_ORIGIN = ("this page came over plain HTTP from {host}: the session cookie is Secure, "
                   "so the browser will not keep it and signing in cannot work. Serve hypodyn "
                   "behind HTTPS, or set HYPODYN_SECURE_COOKIES=false on a trusted network.")


def _login_page(request: Request, settings: Settings, *, error: str = "", next_url: str = "",
                status_code: int = status.HTTP_200_OK) -> HTMLResponse:
    token = new_secret()
    host = request.url.hostname or ""
    warning = (INSECURE_ORIGIN.format(host=host) if settings.secure_cookies
               and request.url.scheme == "http" and host not in LOOPBACK_HOSTS else "")
    response = render(request, "login.html", {"error": error, "next": _safe_next(next_url),
                                              "login_csrf": token, "warning": warning},
                      status_code)
    response.set_cookie(LOGIN_CSRF_COOKIE, token, max_age=LOGIN_CSRF_MAX_AGE_S,
                        path=COOKIE_PATH, httponly=True, samesite="strict",
                        secure=settings.secure_cookies)
    return response


@router.get("/login")
def login_form(request: Request, settings: SettingsDep, next: str = "") -> HTMLResponse:
    return _login_page(request, settings, next_url=next)


@router.post("/login")
def login(request: Request, session: SessionDep, settings: SettingsDep,
          token: Annotated[str, Form(max_length=200)] = "",
          csrf: Annotated[str, Form(max_length=200)] = "",
          next: Annotated[str, Form(max_length=2000)] = "") -> Response:
    """Check the pasted token as the API would, open a session, set its cookie."""
    if not same_token(request.cookies.get(LOGIN_CSRF_COOKIE, ""), csrf):
        return _login_page(request, settings, error=CSRF_REFUSED, next_url=next,
                           status_code=status.HTTP_403_FORBIDDEN)
    auth = authenticate_token(settings, token.strip()) if token.strip() else None
    if auth is None:
        return _login_page(request, settings, next_url=next,
                           error="that token is not valid (unknown, revoked or expired)",
                           status_code=status.HTTP_401_UNAUTHORIZED)
    prune_sessions(session=session)  # expired sign-ins go when a new one comes
    secret, _ = open_session(session=session, auth=auth, hours=settings.browser_session_hours)
    session.commit()
    response = RedirectResponse(_safe_next(next), status.HTTP_303_SEE_OTHER)
    response.set_cookie(COOKIE, secret, max_age=int(settings.browser_session_hours * 3600),
                        path=COOKIE_PATH, httponly=True, samesite="strict",
                        secure=settings.secure_cookies)
    response.delete_cookie(LOGIN_CSRF_COOKIE, path=COOKIE_PATH)
    return response


@router.get("/logout")
def logout_form(request: Request, me: SignedInDep) -> HTMLResponse:
    return render(request, "logout.html", {"me": me})


@router.post("/logout")
def logout(request: Request, session: SessionDep, me: SignedInDep,
           csrf: Annotated[str, Form(max_length=200)] = "") -> Response:
    if not same_token(me.csrf_token, csrf):
        raise PageError(status.HTTP_403_FORBIDDEN, CSRF_REFUSED)
    close_session(session=session, secret=request.cookies.get(COOKIE, ""))
    session.commit()
    response = RedirectResponse(f"{PREFIX}/login", status.HTTP_303_SEE_OTHER)
    response.delete_cookie(COOKIE, path=COOKIE_PATH)
    return response


# --------------------------------------------------------------------------------------------
# Studies
# --------------------------------------------------------------------------------------------


@router.get("/studies")
def studies(request: Request, session: SessionDep, me: SignedInDep,
            offset: Annotated[int, Query(ge=0, le=2**31 - 1)] = 0) -> HTMLResponse:
    rows, count = pages.study_rows(session, me.project, limit=STUDIES_PER_PAGE, offset=offset)
    return render(request, "studies.html", {
        "me": me, "rows": rows, "count": count, "offset": offset,
        "per_page": STUDIES_PER_PAGE, "terminal": pages.TERMINAL_STUDY_STATES})


@router.get("/studies/progress.json")
def studies_progress(session: SessionDep, me: SignedInDep,
                     ids: Annotated[str, Query(max_length=40 * STUDIES_PER_PAGE)] = ""
                     ) -> dict[str, dict[str, Any]]:
    """State and progress of the listed studies (comma-separated ids), for live updates."""
    return pages.progress_of(session, me.project, _ids(ids, "ids"))


def _study_page(session: Session, me: SignedIn, study_id: str) -> pages.StudyPage:
    page = pages.study_page(session, me.project, _uuid(study_id, "study"))
    if page is None:
        raise PageError(status.HTTP_404_NOT_FOUND, "study not found")
    return page


def _kv_maps(analyses: list[pages.AnalysisView]) -> list[dict[str, Any]]:
    return [{"id": str(a.analysis.id), "kv": a.kv} for a in analyses if a.kv]


def _study_plot_data(page: pages.StudyPage) -> dict[str, Any]:
    return {"runs": [r.plot_json() for r in page.runs], "varied": page.varied,
            "title": page.study.name or f"study {page.study.id}",
            "analyses": _kv_maps(page.analyses)}


@router.get("/studies/{study_id}")
def study(request: Request, study_id: str, session: SessionDep, me: SignedInDep,
          notice: Annotated[str, Query(max_length=200)] = "") -> HTMLResponse:
    page = _study_page(session, me, study_id)
    return render(request, "study.html", {"me": me, "page": page, "notice": notice,
                                          "plot_data": _study_plot_data(page)})


@router.get("/studies/{study_id}/live.json")
def study_live(request: Request, study_id: str, session: SessionDep, me: SignedInDep
               ) -> dict[str, Any]:
    """The study's state, progress, runs table body (HTML) and plot data, for live pages."""
    page = _study_page(session, me, study_id)
    body = templates.get_template("_runs_body.html").render(
        {"page": page, "kpi_columns": KPI_COLUMNS, "request": request})
    return {"state": page.study.state, "terminal": page.terminal, "progress": page.progress,
            "finished": page.provenance["finished"], "runs_body": body,
            "plot_data": _study_plot_data(page)}


def _project_study(session: Session, me: SignedIn, study_id: str) -> Study:
    """The signed-in project's study ``study_id``, or a 404 page."""
    found = repository.get_study(session=session, project_id=me.project.id,
                                 study_id=_uuid(study_id, "study"))
    if found is None:
        raise PageError(status.HTTP_404_NOT_FOUND, "study not found")
    return found


def _study_to_change(session: Session, me: SignedIn, study_id: str, csrf: str) -> Study:
    """The study a form changes: the form's CSRF token checked, the token allowed to write."""
    if not same_token(me.csrf_token, csrf):
        raise PageError(status.HTTP_403_FORBIDDEN, CSRF_REFUSED)
    if not me.may_write:
        raise PageError(status.HTTP_403_FORBIDDEN, READ_ONLY_REFUSED)
    return _project_study(session, me, study_id)


def _changed(settings: Settings, background: BackgroundTasks, study: Study, notice: str
             ) -> RedirectResponse:
    """After a committed change: send what the outbox holds, show the study with a notice."""
    background.add_task(dispatch_pending, settings)
    return RedirectResponse(f"{PREFIX}/studies/{study.id}?notice=" + quote(notice),
                            status.HTTP_303_SEE_OTHER)


@router.post("/studies/{study_id}/cancel")
def cancel(study_id: str, session: SessionDep, settings: SettingsDep, me: SignedInDep,
           background: BackgroundTasks, csrf: Annotated[str, Form(max_length=200)] = ""
           ) -> RedirectResponse:
    """Cancel the study as ``POST /api/v1/studies/{id}/cancel`` does."""
    found = _study_to_change(session, me, study_id, csrf)
    cancel_study(session, found)
    session.commit()
    return _changed(settings, background, found, "cancel requested")


@router.post("/studies/{study_id}/resubmit")
def resubmit(study_id: str, session: SessionDep, settings: SettingsDep, me: SignedInDep,
             background: BackgroundTasks, csrf: Annotated[str, Form(max_length=200)] = ""
             ) -> RedirectResponse:
    """Queue the failed runs again as ``POST /api/v1/studies/{id}/resubmit`` does."""
    found = _study_to_change(session, me, study_id, csrf)
    n = resubmit_failed(session, found)
    session.commit()
    return _changed(settings, background, found, f"{n} run{'s' if n != 1 else ''} queued again")


@router.get("/studies/{study_id}/export.{fmt}")
def study_export(study_id: str, fmt: ExportFormat, session: SessionDep, me: SignedInDep
                 ) -> Response:
    """The study's points, as ``GET /api/v1/studies/{id}/export.{fmt}``."""
    found = _project_study(session, me, study_id)
    content, filename = study_points_file(
        found, session.get_one(Design, found.design_id),
        repository.iter_study_points(session=session, study=found), fmt)
    return _attachment(content, MEDIA_TYPES[fmt], filename)


@router.get("/studies/{study_id}/tooth-histories.parquet")
def study_tooth_histories(study_id: str, session: SessionDep, me: SignedInDep) -> Response:
    found = _project_study(session, me, study_id)
    content, filename = study_tooth_histories_file(
        found, session.get_one(Design, found.design_id),
        repository.iter_study_tooth_histories(session=session, study=found))
    return _attachment(content, MEDIA_TYPES["parquet"], filename)


@router.get("/studies/{study_id}/plots/sensitivity.png")
def study_sensitivity_png(study_id: str, session: SessionDep, settings: SettingsDep,
                          me: SignedInDep, kpi: Annotated[str, Query(max_length=64)]
                          = "max_dte_rms") -> Response:
    """The bar plot of ``GET /api/v1/studies/{id}/plots/sensitivity.png`` (409 for a study
    that is not a saltelli or morris design, or not finished)."""
    return sensitivity_png_of(settings, session, _project_study(session, me, study_id), kpi)


@router.get("/studies/{study_id}/report")
def study_report(study_id: str, session: SessionDep, me: SignedInDep,
                 download: bool = False) -> Response:
    """The study's self-contained report (``GET /api/v1/studies/{id}/report.html``), shown
    in the browser, or as a file with ``?download=1``."""
    found = _project_study(session, me, study_id)
    content = render_study_report(session, found).encode()
    if download:
        return _attachment(content, "text/html; charset=utf-8", report_filename(found))
    return Response(content, media_type="text/html; charset=utf-8",
                    headers={"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff",
                             "Content-Security-Policy": REPORT_CSP})


def _attachment(content: bytes, media_type: str, filename: str) -> Response:
    return Response(content, media_type=media_type,
                    headers={"Content-Disposition": f'attachment; filename="{filename}"'})


# --------------------------------------------------------------------------------------------
# Runs and comparison
# --------------------------------------------------------------------------------------------


@router.get("/runs/{run_id}")
def run(request: Request, run_id: str, session: SessionDep, me: SignedInDep) -> HTMLResponse:
    page = pages.run_page(session, me.project, _uuid(run_id, "run"))
    if page is None:
        raise PageError(status.HTTP_404_NOT_FOUND, "run not found")
    title = f"{page.study.name or 'study'} · run {page.run.index}"
    return render(request, "run.html", {
        "me": me, "page": page,
        "plot_data": {"runs": [page.run.plot_json(title)], "varied": [],
                      "title": title, "histories": page.histories,
                      "history_url": f"{PREFIX}/runs/{page.run.id}/tooth-history.json",
                      "analyses": _kv_maps(page.analyses)}})


@router.get("/runs/{run_id}/tooth-history.json")
def run_tooth_history(run_id: str, session: SessionDep, me: SignedInDep,
                      direction: Annotated[str, Query(max_length=16)],
                      point: Annotated[int, Query(ge=0, le=2**31 - 1)],
                      pair: Annotated[int, Query(ge=-(2**31), le=2**31 - 1)]) -> dict[str, Any]:
    found = pages.tooth_history(session, me.project, _uuid(run_id, "run"), direction, point,
                                pair)
    if found is None:
        raise PageError(status.HTTP_404_NOT_FOUND, "tooth history not found")
    return found


@router.get("/runs/{run_id}/plots/mesh-parameters.png")
def run_mesh_parameters(run_id: str, session: SessionDep, me: SignedInDep) -> Response:
    """The run's mesh parameters over one mesh cycle, single- and multi-point (the seed
    paper's Figures 3 and 4), synthesized for the run's design variant as the run did."""
    found = repository.get_run(session=session, project_id=me.project.id,
                               run_id=_uuid(run_id, "run"))
    if found is None:
        raise PageError(status.HTTP_404_NOT_FOUND, "run not found")
    try:
        single, multi = mesh_tables(session, found.study, dict(found.parameters))
    except (SolverInputError, ValueError) as exc:  # StudySpecError, pydantic's errors
        raise PageError(status.HTTP_409_CONFLICT, f"no mesh parameters: {exc}") from None
    title = (f"Mesh parameters: {found.study.name or 'study'}, "
             f"{run_subtitle(found.index, found.parameters)}")
    return png_response(mesh_parameters_figure(single, multi, title=title))


@router.get("/compare")
def compare(request: Request, session: SessionDep, me: SignedInDep,
            runs: Annotated[str, Query(max_length=4000)] = "",
            studies: Annotated[str, Query(max_length=4000)] = "") -> HTMLResponse:
    """``?runs=ID,ID,…`` or ``?studies=ID,ID,…``: side by side, the differences highlighted."""
    if bool(runs) == bool(studies):
        raise PageError(status.HTTP_422_UNPROCESSABLE_CONTENT,
                        "compare takes either runs=ID,ID,… or studies=ID,ID,…")
    result = (pages.compare_runs(session, me.project, _ids(runs, "runs")) if runs else
              pages.compare_studies(session, me.project, _ids(studies, "studies")))
    return render(request, "compare.html", {
        "me": me, "cmp": result,
        "plot_data": {"runs": [r.plot_json(label) | {"group": group}
                               for r, label, group in result.runs],
                      "varied": [], "group_by": True,
                      "title": f"comparison of {len(result.columns)} {result.kind}"}})


# --------------------------------------------------------------------------------------------
# Assets and errors
# --------------------------------------------------------------------------------------------


@cache
def _plotly_js() -> bytes:
    return resources.files("plotly").joinpath("package_data", "plotly.min.js").read_bytes()


@router.get("/static/vendor/plotly.min.js")
def plotly_js() -> Response:
    """Plotly's bundled JavaScript from the installed ``plotly`` package."""
    return Response(_plotly_js(), media_type="text/javascript",
                    headers={"Cache-Control": "public, max-age=86400"})


def install_web(app: FastAPI) -> None:
    """Add the study browser to ``app``: its routes, assets and error pages."""
    app.include_router(router)
    app.mount(f"{PREFIX}/static", StaticFiles(directory=HERE / "static"), name="ui-static")

    @app.exception_handler(SignInRequired)
    async def _sign_in(request: Request, exc: SignInRequired) -> Response:
        if request.url.path.endswith(".json"):
            return JSONResponse({"detail": "sign in first"}, status.HTTP_401_UNAUTHORIZED)
        return RedirectResponse(f"{PREFIX}/login?next={quote(exc.next_url)}",
                                status.HTTP_303_SEE_OTHER)

    @app.exception_handler(PageError)
    async def _page_error(request: Request, exc: PageError) -> Response:
        if request.url.path.endswith(".json"):
            return JSONResponse({"detail": exc.message}, exc.status_code)
        return render(request, "error.html", {"message": exc.message,
                                              "status_code": exc.status_code},
                      exc.status_code)
