"""The teleop page's files as the server serves them (app.page): each with its media type (ES
modules as JavaScript, or the browser refuses them), revalidated on every load (no-cache with
an ETag, so an update shows at once), past the Host and Origin guard the way a browser asks for
module scripts; and nothing else from the page's package."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.page import MEDIA_TYPES
from tests.app.page_files import page_files

FILES = sorted(page_files())


def _port(srv) -> int:
    return int(srv.url.rstrip("/").rsplit(":", 1)[1])


def _url_path(name: str) -> str:
    return "" if name == "index.html" else name


@pytest.mark.parametrize("name", FILES)
def test_each_page_file_is_served_with_its_type_and_revalidated(srv, name):
    with srv.client() as http:
        response = http.get(_url_path(name))
        assert response.status_code == 200
        assert response.headers["content-type"].split(";")[0] == MEDIA_TYPES[Path(name).suffix]
        assert response.headers["cache-control"] == "no-cache"
        etag = response.headers["etag"]
        again = http.get(_url_path(name), headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.headers["etag"] == etag and again.content == b""
    assert again.headers["cache-control"] == "no-cache"


@pytest.mark.parametrize("origin", ["http://127.0.0.1:{port}", "http://localhost:{port}"])
def test_a_module_script_request_from_the_page_passes_the_guard(srv, origin):
    # What a browser sends for <script type="module"> and its imports: a CORS-mode GET, which
    # may carry the page's Origin.
    headers = {
        "Origin": origin.format(port=_port(srv)),
        "Sec-Fetch-Mode": "cors",
        "Sec-Fetch-Dest": "script",
        "Sec-Fetch-Site": "same-origin",
    }
    with srv.client(headers=headers) as http:
        for name in FILES:
            if name.endswith(".js"):
                assert http.get(name).status_code == 200, name


@pytest.mark.parametrize("path", ["__init__.py", "__pycache__/"])
def test_nothing_but_the_page_is_served_from_its_package(srv, path):
    with srv.client() as http:
        assert http.get(path).status_code == 404
