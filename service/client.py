"""A small Python client of the hypodyn API (httpx, synchronous).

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

Every method returns the parsed JSON of the response (SI units) or raises
:class:`HypodynError` carrying the status code and the server's ``detail``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import httpx

from service.lifecycle import TERMINAL_ANALYSIS_STATES, TERMINAL_STUDY_STATES
from solver.vocabulary import ExportFormat, LtcaFileFormat, MeshModel

#: Items fetched per request when a method collects every page.
PAGE_SIZE = 1000


class HypodynError(RuntimeError):
    """The server refused a request: ``status_code`` and its ``detail`` (a string, or the list
    of ``{loc, msg}`` problems of a 422)."""

    def __init__(self, status_code: int, detail: Any) -> None:
        self.status_code, self.detail = status_code, detail
        if isinstance(detail, list):
            text = "; ".join(f"{p.get('loc')}: {p.get('msg')}" if isinstance(p, dict) else str(p)
                             for p in detail)
        else:
            text = str(detail)
        super().__init__(f"HTTP {status_code}: {text}")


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
    transport : httpx.BaseTransport, optional
        For tests (e.g. ``httpx.MockTransport``).
    """

    def __init__(self, base_url: str, token: str, *, timeout: float = 60.0,
                 transport: httpx.BaseTransport | None = None) -> None:
        self.base_url = base_url.rstrip("/")
        self._http = httpx.Client(base_url=self.base_url + "/api/v1", timeout=timeout,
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

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        response = self._http.request(method, path, **kwargs)
        if response.status_code >= 400:
            try:
                detail = response.json().get("detail", response.text)
            except ValueError:
                detail = response.text
            raise HypodynError(response.status_code, detail)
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
        """The open /health report (mode, database reachability)."""
        result: dict[str, Any] = self._http.get(self.base_url + "/health").json()
        return result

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
        """Submit a study; with ``idempotency_key`` a retry returns the same study."""
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else {}
        result: dict[str, Any] = self._json("POST", "/studies", headers=headers,
                                            json={"design_id": design_id, "spec": _read(spec)})
        return result

    def study(self, study_id: str) -> dict[str, Any]:
        """The study with its progress counts."""
        result: dict[str, Any] = self._json("GET", f"/studies/{study_id}")
        return result

    def wait(self, study_id: str, timeout: float = 600.0, poll: float = 1.0) -> dict[str, Any]:
        """Poll until the study is completed, failed or cancelled (``TimeoutError`` after
        ``timeout`` seconds); the final study."""
        deadline = time.monotonic() + timeout
        while True:
            study = self.study(study_id)
            if study["state"] in TERMINAL_STUDY_STATES:
                return study
            if time.monotonic() >= deadline:
                raise TimeoutError(f"study {study_id} still {study['state']} after {timeout:g} s")
            time.sleep(poll)

    def cancel(self, study_id: str) -> dict[str, Any]:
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

    def results(self, study_id: str, filters: Iterable[str] = ()) -> list[dict[str, Any]]:
        """The study's results table: every run's points matching all ``filters``
        (``"dte_peak_to_peak>2e-6"``, SI units), each with its run's index and parameters."""
        return self._all(f"/studies/{study_id}/points", [("filter", f) for f in filters])

    def run(self, run_id: str) -> dict[str, Any]:
        result: dict[str, Any] = self._json("GET", f"/runs/{run_id}")
        return result

    def run_points(self, run_id: str) -> list[dict[str, Any]]:
        return self._all(f"/runs/{run_id}/points")

    def tooth_histories(self, run_id: str) -> list[dict[str, Any]]:
        """Index of a run's per-tooth histories: direction, point_index, pair, frequency."""
        result: list[dict[str, Any]] = self._json("GET", f"/runs/{run_id}/tooth-histories")[
            "data"]
        return result

    def tooth_history(self, run_id: str, *, point: int, pair: int,
                      direction: str = "independent") -> dict[str, Any]:
        """One slice: time (s), roll angle (rad), force and quasi-static force (N) arrays."""
        result: dict[str, Any] = self._json(
            "GET", f"/runs/{run_id}/tooth-history",
            params={"point": point, "pair": pair, "direction": direction})
        return result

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
        except HypodynError as exc:
            if exc.status_code != 404 or exc.detail != "study not found":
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

    def wait_durability(self, analysis_id: str, timeout: float = 600.0, poll: float = 0.5
                        ) -> dict[str, Any]:
        """Poll until the analysis has succeeded or failed (``TimeoutError`` after ``timeout``
        seconds); the final analysis."""
        deadline = time.monotonic() + timeout
        while True:
            analysis = self.durability_analysis(analysis_id)
            if analysis["state"] in TERMINAL_ANALYSIS_STATES:
                return analysis
            if time.monotonic() >= deadline:
                raise TimeoutError(f"durability analysis {analysis_id} still "
                                   f"{analysis['state']} after {timeout:g} s")
            time.sleep(poll)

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
