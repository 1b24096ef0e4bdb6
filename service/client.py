"""A small Python client of the hypodyn API (httpx, synchronous), safe to run in pipelines.

>>> from service.client import HypodynClient
>>> with HypodynClient("http://127.0.0.1:8000", token) as hd:        # doctest: +SKIP
...     design = hd.create_design(Path("design.json"))
...     dataset = hd.upload_ltca(design["id"], Path("ltca.csv"), source_tool="RIKOR")
...     study = hd.submit_study(design["id"], spec)
...     hd.wait(study["id"], timeout=600)
...     rows = hd.results(study["id"], filters=["dte_peak_to_peak>2e-6"])
...     hd.export(study["id"], Path("points.parquet"))
...     analysis = hd.durability(study["id"], required_life_h=3000)  # waits for the worker
...     damage = hd.damage_table(analysis["id"], miner="haibach")

Every method returns the parsed JSON of the response (SI units) or raises an :class:`ApiError`
subclass carrying the status code and the server's ``detail`` (:class:`NotFound`,
:class:`Conflict`, :class:`ValidationFailed` with its located problems, …).

Transient failures are retried (:class:`RetryPolicy`, with tenacity): a connection that could
not be made or broke, and the answers 429, 502, 503 and 504, with exponential backoff and full
jitter, or after the server's ``Retry-After``, within an attempt count and a total deadline.
Every POST creates work, so each carries an ``Idempotency-Key`` the client generates (uuid4),
the same on every retry of that call: a retry after a lost answer gets the first answer back
instead of doing the work twice. :meth:`HypodynClient.wait` and
:meth:`HypodynClient.wait_durability` poll at a growing, jittered interval.
"""

from __future__ import annotations

import json
import logging
import os
import random
import time
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from email.utils import parsedate_to_datetime
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import httpx
from tenacity import (
    RetryCallState,
    Retrying,
    retry_if_exception,
    stop_after_attempt,
    stop_before_delay,
    wait_random_exponential,
)

from service.lifecycle import TERMINAL_ANALYSIS_STATES, TERMINAL_STUDY_STATES
from solver.vocabulary import ExportFormat, LtcaFileFormat, MeshModel

log = logging.getLogger(__name__)

#: The prefix of every API path.
API_PREFIX = "/api/v1"
#: Items fetched per request when a method collects every page.
PAGE_SIZE = 1000
#: Answers worth another try: too many requests, and a gateway or server that is (for now)
#: unavailable (a restart, a database outage: the API answers 503 with ``Retry-After``).
RETRY_STATUSES = frozenset({429, 502, 503, 504})
#: The header that makes a creating POST safe to retry (stored by the server with the answer).
IDEMPOTENCY_HEADER = "Idempotency-Key"


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------


class ApiError(RuntimeError):
    """The server refused a request, or could not be reached.

    ``status_code`` is the HTTP status (None: no answer came), ``detail`` the server's
    ``detail`` (a string, or the list of ``{loc, msg}`` problems of a 422), ``method`` and
    ``path`` the request. ``str()`` is one line naming all of them.
    """

    def __init__(self, status_code: int | None, detail: Any, *, method: str = "",
                 path: str = "") -> None:
        self.status_code, self.detail, self.method, self.path = (status_code, detail, method,
                                                                 path)
        if isinstance(detail, list):
            text = "; ".join(f"{p.get('loc')}: {p.get('msg')}" if isinstance(p, dict) else str(p)
                             for p in detail)
        else:
            text = str(detail)
        where = f" ({method} {path})" if method else ""
        status = "no answer" if status_code is None else f"HTTP {status_code}"
        super().__init__(f"{status}{where}: {text}")


#: The name of :class:`ApiError` before the typed errors (kept for existing callers).
HypodynError = ApiError


class BadRequest(ApiError):
    """400: a body or header the server could not read."""


class Unauthorized(ApiError):
    """401: a missing, invalid, expired or revoked token."""


class Forbidden(ApiError):
    """403: the token may not do this (e.g. a read-only token submitting work)."""


class NotFound(ApiError):
    """404: an unknown id, or another project's resource."""


class Conflict(ApiError):
    """409: the resource's state forbids it, or an ``Idempotency-Key`` reused for another
    request."""


class PayloadTooLarge(ApiError):
    """413: an upload over the server's limit."""


class ValidationFailed(ApiError):
    """422: invalid input; ``problems`` lists every ``{loc, msg}`` the server located."""

    @property
    def problems(self) -> list[dict[str, Any]]:
        if isinstance(self.detail, list):
            return [p if isinstance(p, dict) else {"loc": "", "msg": str(p)}
                    for p in self.detail]
        return [{"loc": "", "msg": str(self.detail)}]


class RateLimited(ApiError):
    """429 still, after the retries."""


class ServerError(ApiError):
    """A 5xx answer: a fault of the server."""


class ServerUnavailable(ServerError):
    """502, 503 or 504 still, or no answer at all (``status_code`` None), after the retries."""


_ERRORS: dict[int, type[ApiError]] = {
    400: BadRequest, 401: Unauthorized, 403: Forbidden, 404: NotFound, 409: Conflict,
    413: PayloadTooLarge, 422: ValidationFailed, 429: RateLimited, 502: ServerUnavailable,
    503: ServerUnavailable, 504: ServerUnavailable,
}


def error_for(status_code: int, detail: Any, *, method: str = "", path: str = "") -> ApiError:
    """The typed error of an answer with ``status_code``."""
    cls = _ERRORS.get(status_code) or (ServerError if status_code >= 500 else ApiError)
    return cls(status_code, detail, method=method, path=path)


def _detail(response: httpx.Response) -> Any:
    """The server's ``detail``, else the body's text (a proxy's HTML page, …)."""
    try:
        body = response.json()
    except ValueError:
        return response.text.strip() or response.reason_phrase
    return body.get("detail", body) if isinstance(body, dict) else body


# --------------------------------------------------------------------------------------------
# Retries
# --------------------------------------------------------------------------------------------


class ClientConfigError(ValueError):
    """A client setting from the environment that cannot be used; names the variable."""


@dataclass(frozen=True)
class RetryPolicy:
    """How a request is retried after a transient failure.

    Parameters
    ----------
    attempts : int
        Tries of one call in all (1: never retry).
    deadline_s : float, s
        No retry starts later than this after the first try (its wait included).
    initial_backoff_s, max_backoff_s : float, s
        The wait before retry *n* is uniform in ``[0, min(max, initial · 2^(n-1))]`` (full
        jitter), unless the server sent ``Retry-After``, which is honoured (up to
        ``max_retry_after_s``).
    max_retry_after_s : float, s
        The longest ``Retry-After`` waited for.
    """

    attempts: int = 10
    deadline_s: float = 120.0
    initial_backoff_s: float = 0.5
    max_backoff_s: float = 15.0
    max_retry_after_s: float = 60.0

    def __post_init__(self) -> None:
        if self.attempts < 1:
            raise ValueError(f"RetryPolicy.attempts must be at least 1, not {self.attempts}")
        for name in ("deadline_s", "initial_backoff_s", "max_backoff_s", "max_retry_after_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"RetryPolicy.{name} must be a number ≥ 0, "
                                 f"not {getattr(self, name)!r}")

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> RetryPolicy:
        """The default policy with ``HYPODYN_CLIENT_RETRY_ATTEMPTS`` and
        ``HYPODYN_CLIENT_RETRY_DEADLINE_S`` applied where set (:class:`ClientConfigError`
        naming a bad one)."""
        env = os.environ if environ is None else environ
        changes: dict[str, Any] = {}
        for name, field, kind in (("HYPODYN_CLIENT_RETRY_ATTEMPTS", "attempts", int),
                                  ("HYPODYN_CLIENT_RETRY_DEADLINE_S", "deadline_s", float)):
            if env.get(name, "").strip():
                try:
                    changes[field] = kind(env[name])
                except ValueError:
                    raise ClientConfigError(f"{name}: not a number: {env[name]!r}") from None
        try:
            return cls(**changes)
        except ValueError as exc:
            raise ClientConfigError(f"{exc} (from HYPODYN_CLIENT_RETRY_*)") from None


#: One try and no retry.
NO_RETRY = RetryPolicy(attempts=1)


class _Transient(Exception):
    """An answer worth another try (:data:`RETRY_STATUSES`), carried through tenacity."""

    def __init__(self, response: httpx.Response) -> None:
        super().__init__(f"HTTP {response.status_code}")
        self.response = response


def retry_after_s(response: httpx.Response, now: datetime | None = None) -> float | None:
    """The wait a ``Retry-After`` header asks for, s (seconds or an HTTP date); None if absent
    or unreadable."""
    value = response.headers.get("Retry-After")
    if value is None:
        return None
    value = value.strip()
    if value.isdigit():
        return float(value)
    try:
        when = parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return max(0.0, (when - (now or datetime.now(UTC))).total_seconds())


def _retryable(exc: BaseException) -> bool:
    # Every request of this client may be sent twice: GETs are safe, every POST carries an
    # Idempotency-Key; so a connection that broke after sending is retried too. A URL or a
    # request this client cannot send is not transient.
    if isinstance(exc, httpx.UnsupportedProtocol | httpx.LocalProtocolError):
        return False
    return isinstance(exc, _Transient | httpx.TransportError)


class _Wait:
    """The server's ``Retry-After`` when it sent one, else exponential backoff, full jitter."""

    def __init__(self, policy: RetryPolicy) -> None:
        self.policy = policy
        self.backoff = wait_random_exponential(multiplier=policy.initial_backoff_s,
                                               max=policy.max_backoff_s)

    def __call__(self, state: RetryCallState) -> float:
        exc = state.outcome.exception() if state.outcome is not None else None
        if isinstance(exc, _Transient):
            asked = retry_after_s(exc.response)
            if asked is not None:
                return min(asked, self.policy.max_retry_after_s)
        return float(self.backoff(state))


def _log_retry(state: RetryCallState) -> None:
    exc = state.outcome.exception() if state.outcome is not None else None
    method, path = state.args[:2] if len(state.args) >= 2 else ("", "")
    log.warning("%s %s%s: %s; retry %d in %.2f s", method, API_PREFIX, path,
                exc if isinstance(exc, _Transient) else f"{type(exc).__name__}: {exc}",
                state.attempt_number, state.upcoming_sleep)


def _grow(interval: float, cap: float) -> float:
    """The next poll interval: ×1.5, at most ``cap``."""
    return min(cap, interval * 1.5)


def _read(source: Mapping[str, Any] | Path | str) -> Any:
    """A JSON document given as a mapping, a path or JSON text."""
    if isinstance(source, Mapping):
        return dict(source)
    if isinstance(source, Path):
        return json.loads(source.read_text(encoding="utf-8"))
    return json.loads(source)


class HypodynClient:
    """Client of one server, authenticated as one project.

    Parameters
    ----------
    base_url : str
        Server root, e.g. ``http://127.0.0.1:8000`` (the ``/api/v1`` prefix is added).
    token : str
        The project's bearer token.
    timeout : float, s
        Per-request timeout.
    retry : RetryPolicy, optional
        Retries of transient failures (default :meth:`RetryPolicy.from_env`; :data:`NO_RETRY`
        for none).
    transport : httpx.BaseTransport, optional
        Another transport (a proxy, a test client's).
    """

    def __init__(self, base_url: str, token: str, *, timeout: float = 60.0,
                 retry: RetryPolicy | None = None,
                 transport: httpx.BaseTransport | None = None) -> None:
        self.base_url = base_url.rstrip("/")
        self.retry = retry if retry is not None else RetryPolicy.from_env()
        self._http = httpx.Client(base_url=self.base_url + API_PREFIX, timeout=timeout,
                                  headers={"Authorization": f"Bearer {token}"},
                                  transport=transport)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> HypodynClient:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- plumbing ------------------------------------------------------------------------------

    def _send(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """One try: the response, or :class:`_Transient` for an answer worth another."""
        response = self._http.request(method, path, **kwargs)
        if response.status_code in RETRY_STATUSES:
            response.read()
            raise _Transient(response)
        return response

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """Send with retries (a POST with its Idempotency-Key, the same on every retry); the
        response, or the typed :class:`ApiError` of a refusal."""
        if method.upper() == "POST":
            headers = dict(kwargs.pop("headers", None) or {})
            headers.setdefault(IDEMPOTENCY_HEADER, str(uuid.uuid4()))
            kwargs["headers"] = headers
        policy = self.retry
        retrying = Retrying(
            retry=retry_if_exception(_retryable), wait=_Wait(policy),
            stop=stop_after_attempt(policy.attempts) | stop_before_delay(policy.deadline_s),
            before_sleep=_log_retry, reraise=True)
        where = {"method": method.upper(), "path": API_PREFIX + path}
        try:
            response = retrying(self._send, method, path, **kwargs)
        except _Transient as exc:
            raise error_for(exc.response.status_code, _detail(exc.response), **where) from None
        except httpx.TransportError as exc:
            raise ServerUnavailable(None, f"cannot reach {self.base_url}: "
                                          f"{type(exc).__name__}: {exc}", **where) from exc
        if response.status_code >= 400:
            raise error_for(response.status_code, _detail(response), **where)
        return response

    def _json(self, method: str, path: str, **kwargs: Any) -> Any:
        return self._request(method, path, **kwargs).json()

    def _all(self, path: str, params: list[tuple[str, Any]] | None = None) -> list[Any]:
        """Every item of a paged list."""
        items: list[Any] = []
        while True:
            page = self._json("GET", path, params=[*(params or []), ("limit", PAGE_SIZE),
                                                   ("offset", len(items))])
            items += page["data"]
            if not page["data"] or len(items) >= page["count"]:
                return items

    def health(self) -> dict[str, Any]:
        """The open /health report (mode, database reachability); 503 while the database is
        unreachable is an answer here, not an error."""
        result: dict[str, Any] = self._http.get(self.base_url + "/health").json()
        return result

    def _poll(self, fetch: Callable[[], dict[str, Any]], done: Callable[[dict[str, Any]], bool],
              what: str, timeout: float, poll: float, max_poll: float) -> dict[str, Any]:
        """``fetch()`` until ``done``: the first interval ``poll``, each next one ×1.5 up to
        ``max_poll``, each jittered by ±20 %, none past ``timeout`` (then ``TimeoutError``)."""
        deadline = time.monotonic() + timeout
        interval = poll
        while True:
            item = fetch()
            if done(item):
                return item
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{what} still {item['state']} after {timeout:g} s")
            time.sleep(min(left, interval * random.uniform(0.8, 1.2)))
            interval = _grow(interval, max_poll)

    # -- designs and LTCA ---------------------------------------------------------------------

    def create_design(self, design: Mapping[str, Any] | Path | str) -> dict[str, Any]:
        """Store a design (idempotent: the same design returns the same resource)."""
        result: dict[str, Any] = self._json("POST", "/designs", json=_read(design))
        return result

    def design(self, design_id: str) -> dict[str, Any]:
        result: dict[str, Any] = self._json("GET", f"/designs/{design_id}")
        return result

    def designs(self) -> list[dict[str, Any]]:
        return self._all("/designs")

    def upload_ltca(self, design_id: str, data: str | bytes | Path, *,
                    fmt: LtcaFileFormat | None = None, source_tool: str | None = None,
                    source_version: str | None = None, notes: str | None = None
                    ) -> dict[str, Any]:
        """Upload an LTCA file (neutral format) for a design; ``fmt`` defaults to the file's
        suffix, else to JSON when the text starts with ``{``."""
        if isinstance(data, Path):
            fmt = fmt or ("json" if data.suffix.lower() == ".json" else "csv")
            content = data.read_bytes()
        else:
            content = data.encode("utf-8") if isinstance(data, str) else data
            fmt = fmt or ("json" if content.lstrip().startswith(b"{") else "csv")
        params = {k: v for k, v in (("source_tool", source_tool),
                                    ("source_version", source_version), ("notes", notes))
                  if v is not None}
        media = "application/json" if fmt == "json" else "text/csv"
        result: dict[str, Any] = self._json("POST", f"/designs/{design_id}/ltca",
                                            content=content, params=params,
                                            headers={"Content-Type": media})
        return result

    def ltca(self, dataset_id: str) -> dict[str, Any]:
        result: dict[str, Any] = self._json("GET", f"/ltca/{dataset_id}")
        return result

    def mesh(self, dataset_id: str, *, model: MeshModel = "multi",
             torque: float | None = None) -> dict[str, Any]:
        """Mesh parameters synthesized from a dataset (torque in N·m)."""
        params: dict[str, Any] = {"model": model}
        if torque is not None:
            params["torque"] = torque
        result: dict[str, Any] = self._json("GET", f"/ltca/{dataset_id}/mesh", params=params)
        return result

    # -- studies ------------------------------------------------------------------------------

    def submit_study(self, design_id: str, spec: Mapping[str, Any] | Path | str, *,
                     idempotency_key: str | None = None) -> dict[str, Any]:
        """Submit a study. The client's own retries never submit it twice (each call has its
        key); give ``idempotency_key`` to make a re-run of the caller (a pipeline step run
        again) return the same study too."""
        headers = {IDEMPOTENCY_HEADER: idempotency_key} if idempotency_key else {}
        result: dict[str, Any] = self._json("POST", "/studies", headers=headers,
                                            json={"design_id": design_id, "spec": _read(spec)})
        return result

    def derive(self, study_id: str, patch: Sequence[Mapping[str, Any]], *,
               name: str | None = None, idempotency_key: str | None = None
               ) -> dict[str, Any]:
        """Derive a study from ``study_id``: its spec changed by the RFC 6902 ``patch``
        (``[{"op": "replace", "path": "/space/parameters/backlash", "value": [1e-4]}]``),
        named ``name`` (default: the parent's). The new study (``parent_id`` set); its runs
        whose inputs are unchanged reuse the parent's results."""
        headers = {IDEMPOTENCY_HEADER: idempotency_key} if idempotency_key else {}
        body: dict[str, Any] = {"patch": [dict(op) for op in patch]}
        if name is not None:
            body["name"] = name
        result: dict[str, Any] = self._json("POST", f"/studies/{study_id}/derive",
                                            headers=headers, json=body)
        return result

    def study(self, study_id: str) -> dict[str, Any]:
        """The study with its progress counts."""
        result: dict[str, Any] = self._json("GET", f"/studies/{study_id}")
        return result

    def wait(self, study_id: str, timeout: float = 600.0, poll: float = 0.5,
             max_poll: float = 10.0,
             on_update: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
        """Poll until the study is completed, failed or cancelled, first after ``poll`` s,
        then less often, at most every ``max_poll`` s (``TimeoutError`` after ``timeout``
        seconds); the final study. ``on_update`` gets every study fetched (a progress bar)."""

        def fetch() -> dict[str, Any]:
            study = self.study(study_id)
            if on_update is not None:
                on_update(study)
            return study

        return self._poll(fetch, lambda s: s["state"] in TERMINAL_STUDY_STATES,
                          f"study {study_id}", timeout, poll, max_poll)

    def studies(self) -> list[dict[str, Any]]:
        """The project's studies (summaries without their specs), newest first (every
        page)."""
        return self._all("/studies")

    def cancel(self, study_id: str) -> dict[str, Any]:
        """Request cancellation of the study (runs no worker holds stop now, running ones at
        their next chunk); the study."""
        result: dict[str, Any] = self._json("POST", f"/studies/{study_id}/cancel")
        return result

    def resubmit(self, study_id: str) -> int:
        """Queue the failed runs again; how many."""
        return int(self._json("POST", f"/studies/{study_id}/resubmit")["resubmitted"])

    def runs(self, study_id: str, *, state: str | None = None,
             any_point: Iterable[str] = ()) -> list[dict[str, Any]]:
        """The study's runs; ``any_point`` filters keep runs with a point matching all."""
        params = [("any_point", f) for f in any_point]
        if state is not None:
            params.append(("state", state))
        return self._all(f"/studies/{study_id}/runs", params)

    # -- results ------------------------------------------------------------------------------

    def results(self, study_id: str, filters: Iterable[str] = (), *, extra: bool = False
                ) -> list[dict[str, Any]]:
        """The study's results table: every run's points matching all ``filters``
        (``"dte_peak_to_peak>2e-6"``, SI units), each with its run's index and parameters;
        with ``extra`` also each point's per-interface arrays and harmonics (``extra``)."""
        params = [("filter", f) for f in filters] + ([("include", "extra")] if extra else [])
        return self._all(f"/studies/{study_id}/points", params)

    def kpis(self, study_id: str, filters: Iterable[str] = (), *, sort: str = "index",
             order: Literal["asc", "desc"] = "asc") -> list[dict[str, Any]]:
        """The study's KPI table: one row per run (id, index, state, ``reused_from``,
        ``param.<path>`` per parameter, the stored figures of merit, SI units) matching all
        ``filters`` (``"max_dte_rms>2e-6"``, ``"param.operating.pinion_torque>=100"``),
        sorted on ``sort`` (missing values last)."""
        params = [("filter", f) for f in filters] + [("sort", sort), ("order", order)]
        return self._all(f"/studies/{study_id}/kpis", params)

    def export_kpis(self, study_id: str, path: Path | None = None,
                    fmt: ExportFormat | None = None, filters: Iterable[str] = (), *,
                    sort: str = "index", order: Literal["asc", "desc"] = "asc") -> bytes:
        """The study's KPI table as CSV or Parquet (default from ``path``'s suffix, else
        Parquet); written to ``path`` when given."""
        fmt = fmt or ("csv" if path is not None and path.suffix.lower() == ".csv"
                      else "parquet")
        params = [("filter", f) for f in filters] + [("sort", sort), ("order", order)]
        content = self._request("GET", f"/studies/{study_id}/kpis.{fmt}", params=params).content
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
        return content

    def sensitivity(self, study_id: str, kpi: str) -> dict[str, Any]:
        """Sensitivity indices of ``kpi`` over a saltelli or morris study: Sobol' S1, ST (S2)
        with confidence half-widths, or Morris mu, mu_star, sigma, mu_star_conf, per
        parameter (``indices[path][name]``)."""
        result: dict[str, Any] = self._json("GET", f"/studies/{study_id}/sensitivity",
                                            params={"kpi": kpi})
        return result

    def sensitivity_plot(self, study_id: str, kpi: str, path: Path | None = None) -> bytes:
        """PNG bar plot of ``kpi``'s sensitivity indices; written to ``path`` when given."""
        content = self._request("GET", f"/studies/{study_id}/plots/sensitivity.png",
                                params={"kpi": kpi}).content
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
        return content

    def run(self, run_id: str) -> dict[str, Any]:
        result: dict[str, Any] = self._json("GET", f"/runs/{run_id}")
        return result

    def run_points(self, run_id: str, *, extra: bool = False) -> list[dict[str, Any]]:
        """A run's points (with ``extra``, their per-interface arrays too)."""
        return self._all(f"/runs/{run_id}/points", [("include", "extra")] if extra else None)

    def tooth_histories(self, run_id: str) -> list[dict[str, Any]]:
        """Index of a run's per-tooth histories: direction, point_index, pair, frequency
        (every page)."""
        return self._all(f"/runs/{run_id}/tooth-histories")

    def tooth_history(self, run_id: str, *, point: int, pair: int,
                      direction: str = "independent") -> dict[str, Any]:
        """One slice: time (s), roll angle (rad), force and quasi-static force (N) arrays."""
        result: dict[str, Any] = self._json(
            "GET", f"/runs/{run_id}/tooth-history",
            params={"point": point, "pair": pair, "direction": direction})
        return result

    def run_plot(self, run_id: str, path: Path | None = None) -> bytes:
        """PNG of a run's sweep: DTE, dynamic force, dynamic factor and separation against
        mesh frequency; written to ``path`` when given."""
        return self._download(f"/runs/{run_id}/plots/frequency-response.png", path)

    def export(self, study_id: str, path: Path | None = None,
               fmt: ExportFormat | None = None) -> bytes:
        """The bulk export of a study's points (Parquet or CSV; default from ``path``'s
        suffix, else Parquet); written to ``path`` when given."""
        fmt = fmt or ("csv" if path is not None and path.suffix.lower() == ".csv"
                      else "parquet")
        return self._download(f"/studies/{study_id}/export.{fmt}", path)

    def export_tooth_histories(self, study_id: str, path: Path | None = None) -> bytes:
        """Every tooth history of a study, as Parquet (long format)."""
        return self._download(f"/studies/{study_id}/tooth-histories.parquet", path)

    def report(self, study_id: str, path: Path | None = None) -> bytes:
        """The study's design-review report: one self-contained HTML file (UTF-8), written
        to ``path`` when given."""
        return self._download(f"/studies/{study_id}/report.html", path)

    def _download(self, url: str, path: Path | None) -> bytes:
        content = self._request("GET", url).content
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
        return content

    # -- durability ---------------------------------------------------------------------------

    def durability(self, run_or_study_id: str, request: Mapping[str, Any] | Path | str | None
                   = None, *, wait: bool = True, timeout: float = 600.0, poll: float = 0.5,
                   **fields: Any) -> dict[str, Any]:
        """Request a durability analysis of a study (every run) or, if no study has that id,
        of a run; with ``wait`` poll until it has succeeded or failed and return it.

        The body is ``request`` (a mapping, a JSON path or JSON text) updated with ``fields``
        (``duty``, ``material``, ``stress_factors``, ``required_life_h``, ``wear_coefficient``,
        ``miner_variants``, ``block_duration_s``, …; SI units, lives in h).
        """
        body = {**(_read(request) if request is not None else {}), **fields}
        try:
            created = self._json("POST", f"/studies/{run_or_study_id}/durability", json=body)
        except NotFound as exc:
            if exc.detail != "study not found":
                raise
            created = self._json("POST", f"/runs/{run_or_study_id}/durability", json=body)
        if not wait:
            result: dict[str, Any] = created
            return result
        return self.wait_durability(created["id"], timeout=timeout, poll=poll)

    def durability_analysis(self, analysis_id: str) -> dict[str, Any]:
        """The analysis: state, request, and once succeeded summary and provenance."""
        result: dict[str, Any] = self._json("GET", f"/durability/{analysis_id}")
        return result

    def wait_durability(self, analysis_id: str, timeout: float = 600.0, poll: float = 0.5,
                        max_poll: float = 10.0) -> dict[str, Any]:
        """Poll (as :meth:`wait`) until the analysis has succeeded or failed
        (``TimeoutError`` after ``timeout`` seconds); the final analysis."""
        return self._poll(lambda: self.durability_analysis(analysis_id),
                          lambda a: a["state"] in TERMINAL_ANALYSIS_STATES,
                          f"durability analysis {analysis_id}", timeout, poll, max_poll)

    def damage_table(self, analysis_id: str, *, miner: str | None = None,
                     member: str | None = None, flank: str | None = None,
                     mode: str | None = None) -> list[dict[str, Any]]:
        """The damage table (one row per Miner variant, member, flank, mode and tooth: damage
        per block, life in h, safety factor; null = infinite), optionally filtered."""
        params = [(k, v) for k, v in (("miner", miner), ("member", member), ("flank", flank),
                                      ("mode", mode)) if v is not None]
        return self._all(f"/durability/{analysis_id}/damage", params)

    def load_distribution(self, analysis_id: str) -> dict[str, Any]:
        """LDD/LRD of the duty: torque bin edges (N·m), time (s) and revolutions per bin."""
        result: dict[str, Any] = self._json("GET", f"/durability/{analysis_id}/ldd")
        return result

    def kv_map(self, analysis_id: str) -> dict[str, Any]:
        """K_v over torque × speed with contact-loss masks, and per simulated point."""
        result: dict[str, Any] = self._json("GET", f"/durability/{analysis_id}/kv-map")
        return result

    def export_durability(self, analysis_id: str, path: Path | None = None,
                          fmt: ExportFormat | None = None) -> bytes:
        """The damage table with units and provenance (Parquet schema metadata, or ``#``
        lines above the CSV header); format from ``path``'s suffix, else Parquet."""
        fmt = fmt or ("csv" if path is not None and path.suffix.lower() == ".csv"
                      else "parquet")
        return self._download(f"/durability/{analysis_id}/export.{fmt}", path)

    def durability_plot(self, analysis_id: str, kind: Literal["damage", "kv-map"],
                        path: Path | None = None) -> bytes:
        """PNG: damage per tooth, or the K_v map."""
        return self._download(f"/durability/{analysis_id}/plots/{kind}.png", path)
