"""``/docs`` and ``/redoc`` are served offline: their HTML names only this server's assets
(packaged by fastapi-offline), no CDN and no Google font; the assets are served with their
media types and a validator, and nothing else of the package folder is reachable. The pages
rendered in a real browser: tests/browser/test_docs.py."""

from __future__ import annotations

import re
from importlib import resources

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.api.docs import ASSET_PACKAGE, ASSETS, REWRITES

pytestmark = pytest.mark.integration

#: Every URL an HTML page names in src=, href= or a spec-url / url: setting.
URL = re.compile(r"""(?:src|href|spec-url)=["']([^"']+)["']|url: ?["']([^"']+)["']""")


@pytest.fixture(scope="module")
def client(app: FastAPI) -> TestClient:
    return TestClient(app)


def _urls(html: str) -> set[str]:
    return {a or b for a, b in URL.findall(html)}


def test_swagger_ui_page_names_only_local_assets(client: TestClient) -> None:
    page = client.get("/docs")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert _urls(page.text) == {"/static/docs/swagger-ui.css", "/static/docs/favicon.png",
                                "/static/docs/swagger-ui-bundle.js", "/openapi.json"}
    assert "https://" not in page.text and "http://" not in page.text
    assert '"validatorUrl": null' in page.text  # no badge image from validator.swagger.io
    assert "oauth2RedirectUrl: window.location.origin + '/docs/oauth2-redirect'" in page.text


def test_redoc_page_names_only_local_assets_and_no_google_font(client: TestClient) -> None:
    page = client.get("/redoc")
    assert page.status_code == 200
    assert _urls(page.text) == {"/static/docs/favicon.png", "/static/docs/redoc.standalone.js",
                                "/openapi.json"}
    assert "fonts.googleapis" not in page.text and "https://" not in page.text


def test_oauth2_redirect_page_is_served(client: TestClient) -> None:
    page = client.get("/docs/oauth2-redirect")
    assert page.status_code == 200 and "oauth2" in page.text


def test_assets_are_the_packaged_files_with_media_type_and_validator(client: TestClient
                                                                       ) -> None:
    folder = resources.files(ASSET_PACKAGE).joinpath("static")
    for name, media_type in ASSETS.items():
        got = client.get(f"/static/docs/{name}")
        assert got.status_code == 200, name
        assert got.headers["content-type"] == media_type, name
        packaged = folder.joinpath(name).read_bytes()
        if name == "redoc.standalone.js":  # its one CDN reference (the Redocly logo) replaced
            assert packaged.count(b"https://cdn.redoc.ly/") == 1
            assert got.content == packaged.replace(b"https://cdn.redoc.ly/redoc/logo-mini.svg",
                                                   REWRITES[name][0][1])
            assert b"cdn.redoc.ly" not in got.content
        else:
            assert got.content == packaged, name
        assert got.headers["cache-control"] == "public, max-age=86400"
        again = client.get(f"/static/docs/{name}", headers={"If-None-Match": got.headers["etag"]})
        assert again.status_code == 304 and again.content == b"", name
    gzipped = client.get("/static/docs/swagger-ui-bundle.js", headers={"Accept-Encoding": "gzip"})
    assert gzipped.headers["content-encoding"] == "gzip"


@pytest.mark.parametrize("name", ["index.html", "..%2F__init__.py", "swagger-ui.css.map"])
def test_other_names_are_not_found(client: TestClient, name: str) -> None:
    got = client.get(f"/static/docs/{name}")
    assert got.status_code == 404
    assert got.json() == {"detail": "asset not found"} or name.startswith("..")


def test_docs_routes_stay_out_of_the_openapi_document(app: FastAPI) -> None:
    paths = app.openapi()["paths"]
    assert not [p for p in paths if p.startswith(("/docs", "/redoc", "/static"))]
