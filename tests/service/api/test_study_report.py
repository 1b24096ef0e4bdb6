"""The study report (``GET /studies/{id}/report.html``) and the sweep overlay
(``GET /studies/{id}/plots/sweep-overlay.png``) on real parts: a small NLTV study of the
reference design (built-in LTCA, 2 torques × 2 mesh frequencies) runs on the embedded pool;
its report is one self-contained HTML document naming the design hash and the solver
version, with the damage table only once a durability analysis of the study has succeeded.
Another project's study is 404; a ``color_by`` the runs lack is 422 naming the parameter."""

from __future__ import annotations

import base64
import io
import re
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest
from matplotlib.image import imread

from service.db.models import Study
from service.db.session import write_session
from service.export import hypodyn_version
from tests.kit.api import Api
from tests.kit.factories import design_body, insert_results, ltca_csv
from tests.service.api.test_durability_api import _analyse, _finished_study
from worker.embedded import start_embedded_pool, stop_embedded_pool

pytestmark = pytest.mark.integration

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: The overlay's size at the routes' 100 dpi: 12 × 8 inches.
OVERLAY_PX = (800, 1200)
#: Where the tests leave the report's images for a person to look at.
ARTIFACTS = Path("out/test-artifacts/study-report")


@pytest.fixture()
def pool(api: Api) -> Iterator[Api]:
    """The API with the embedded worker pool running."""
    start_embedded_pool(api.settings)
    yield api
    stop_embedded_pool()


class _Document(HTMLParser):
    """The tags, attributes and text of an HTML document."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def _parse(html: str) -> _Document:
    doc = _Document()
    doc.feed(html)
    doc.close()
    return doc


def _images(doc: _Document) -> list[bytes]:
    """Every <img> of ``doc`` decoded (each must be a base64 PNG data URI)."""
    out = []
    for tag, attrs in doc.tags:
        if tag == "img":
            src = attrs.get("src") or ""
            assert src.startswith("data:image/png;base64,"), src[:80]
            data = base64.b64decode(src.split(",", 1)[1], validate=True)
            assert data.startswith(PNG_MAGIC)
            out.append(data)
    return out


def _self_contained(html: str) -> _Document:
    """``html`` is one document referring to nothing outside itself."""
    assert html.lstrip().lower().startswith("<!doctype html>")
    assert html.lower().count("<html") == 1 and html.lower().count("</html>") == 1
    for pattern in (r'src\s*=\s*"?\s*(https?:|//)', r'href\s*=\s*"?\s*(https?:|//)',
                    r"url\(\s*['\"]?\s*(https?:|//)", r"@import", r"<script", r"<link"):
        assert not re.search(pattern, html, re.IGNORECASE), pattern
    return _parse(html)


def _report(api: Api, study_id: str) -> tuple[str, _Document]:
    response = api.a.get(f"/studies/{study_id}/report.html")
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "text/html; charset=utf-8"
    assert response.headers["content-disposition"] == (
        f'attachment; filename="hypodyn-study-{study_id[:8]}.html"')
    return response.text, _self_contained(response.text)


def _save(images: list[bytes], name: str) -> None:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    for k, data in enumerate(images):
        (ARTIFACTS / f"{name}-{k}.png").write_bytes(data)


def test_report_is_self_contained_and_gains_the_damage_table_with_durability(pool: Api
                                                                              ) -> None:
    api = pool
    study_id, runs = _finished_study(api)
    study = api.a.get(f"/studies/{study_id}").json()
    design = api.a.get(f"/designs/{study['design_id']}").json()

    html, doc = _report(api, study_id)
    text = " ".join(doc.text)
    assert design["content_hash"] in text and f"hypodyn {hypodyn_version()}" in text
    assert "study 'durability'" in text and "built-in LTCA" in text
    assert "operating.pinion_torque" in text
    images = _images(doc)
    assert len(images) == 2  # mesh parameters and the sweep overlay
    _save(images, "without-durability")
    assert 'id="damage"' not in html and "No durability analysis of this study has succeeded" \
        in text
    rows = [a for t, a in doc.tags if t == "tr"]
    assert len(rows) >= len(runs) + 1

    analysis = _analyse(api.a, f"/studies/{study_id}/durability")
    html, doc = _report(api, study_id)
    text = " ".join(doc.text)
    assert 'id="damage"' in html and analysis["id"] in text
    assert "Damage table: the worst tooth of each member, flank and failure mode" in text
    damage = api.a.get(f"/durability/{analysis['id']}/damage").json()["data"]
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for r in damage:
        groups.setdefault((r["miner"], r["member"], r["flank"], r["mode"]), []).append(r)
    loaded = {k: max(v, key=lambda r: r["damage_per_block"]) for k, v in groups.items()
              if max(r["damage_per_block"] for r in v) > 0}
    table = html[html.index('<table class="damage">'):]
    table = table[:table.index("</table>")]
    assert table.count("<tr>") == 1 + len(loaded) and loaded
    for (miner, member, flank, mode), top in loaded.items():
        factor = min(r["safety_factor"] for r in groups[(miner, member, flank, mode)]
                     if r["safety_factor"] is not None)
        assert (f"<td>{miner}</td><td>{member}</td><td>{flank}</td><td>{mode}</td>"
                f'<td class="num">{top["tooth"]} of ') in table
        assert f'<td class="num">{top["damage_per_block"]:.4g}</td>' in table
        assert f'<td class="num">{factor:.4g}</td>' in table
    images = _images(doc)
    assert len(images) == 4  # and the K_v map and the damage per tooth
    _save(images, "with-durability")


def test_sweep_overlay_png_has_the_expected_size(pool: Api) -> None:
    api = pool
    study_id, _ = _finished_study(api)
    response = api.a.get(f"/studies/{study_id}/plots/sweep-overlay.png")
    assert response.status_code == 200 and response.headers["content-type"] == "image/png"
    assert response.content.startswith(PNG_MAGIC)
    assert imread(io.BytesIO(response.content)).shape[:2] == OVERLAY_PX
    by = api.a.get(f"/studies/{study_id}/plots/sweep-overlay.png",
                   params={"color_by": "operating.pinion_torque"})
    assert by.status_code == 200 and by.content.startswith(PNG_MAGIC)
    bad = api.a.get(f"/studies/{study_id}/plots/sweep-overlay.png",
                    params={"color_by": "backlash"})
    assert bad.status_code == 422
    assert bad.json() == {"detail": [{
        "loc": "query.color_by",
        "msg": "not a parameter of this study's runs: 'backlash' (they have "
               "['operating.pinion_torque'])"}]}


def test_another_projects_study_and_unknown_ids_are_404(api: Api) -> None:
    design = api.a.post("/designs", json=design_body()).json()
    study_id, _ = insert_results(api.settings, api.tenant_a.project_id, design["id"],
                                 [[1e-6, 2e-6, 1e-6]])
    for path in ("report.html", "plots/sweep-overlay.png"):
        assert api.a.get(f"/studies/{study_id}/{path}").status_code == 200
        other = api.b.get(f"/studies/{study_id}/{path}")
        assert other.status_code == 404 and other.json() == {"detail": "study not found"}
        zero = api.a.get(f"/studies/00000000-0000-0000-0000-000000000000/{path}")
        assert zero.status_code == 404 and zero.json() == {"detail": "study not found"}
        assert api.anon.get(f"/studies/{study_id}/{path}").status_code == 401


def test_overlay_of_a_study_without_results_is_404_and_its_report_says_so(api: Api) -> None:
    design = api.a.post("/designs", json=design_body()).json()
    study_id = str(insert_results(api.settings, api.tenant_a.project_id, design["id"], [])[0])
    overlay = api.a.get(f"/studies/{study_id}/plots/sweep-overlay.png")
    assert overlay.status_code == 404 and overlay.json() == {"detail": "study results not found"}
    _, doc = _report(api, study_id)
    assert "No run of this study has stored results yet." in " ".join(doc.text)
    assert _images(doc) == []


def test_report_of_an_ltca_study_names_its_dataset_and_plots_its_mesh(api: Api) -> None:
    design = api.a.post("/designs", json=design_body()).json()
    dataset = api.a.post(f"/designs/{design['id']}/ltca", content=ltca_csv(),
                         headers={"Content-Type": "text/csv"},
                         params={"source_tool": "RIKOR", "source_version": "12.1"}).json()
    study_id, _ = insert_results(api.settings, api.tenant_a.project_id, design["id"],
                                 [[1e-6, 2e-6, 1e-6], [2e-6, 1e-6, 1e-6]])
    with write_session(api.settings) as session:  # the spec a submission stores
        study = session.get_one(Study, study_id)
        study.name = '<script>alert("x")</script> & co'  # text, never markup
        study.spec = {
            "name": "stored", "mesh": {"kind": "ltca", "ltca_dataset_id": dataset["id"],
                                       "model": "multi", "torque": None},
            "analysis": {"kind": "nltv", "record_cycles": 8,
                         "sweep": {"start_hz": 1000.0, "stop_hz": 3000.0, "n": 3,
                                   "mode": "independent", "direction": "both"}},
            "space": {"kind": "list", "parameters": {"backlash": [1e-4, 2e-4]}}}
    html, doc = _report(api, str(study_id))  # no <script> in it: the name is escaped
    assert "&lt;script&gt;alert(&#34;x&#34;)&lt;/script&gt; &amp; co" in html
    text = " ".join(doc.text)
    assert (f"dataset {dataset['id']} (csv, RIKOR 12.1, sha256 "
            f"{dataset['content_hash'][:16]}…)") in text
    assert "1000–3000 Hz mesh frequency, 3 points, independent" in text
    images = _images(doc)
    assert len(images) == 2  # the LTCA's mesh parameters and the overlay
    assert imread(io.BytesIO(images[0])).shape[:2] == (800, 1100)  # 11 × 8 in at 100 dpi
    _save(images, "ltca")
