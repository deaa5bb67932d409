"""The teleop page's files as the server serves them (app.page): each with its media type (ES
modules as JavaScript, or the browser refuses them), revalidated on every load (no-cache with
an ETag, so an update shows at once), gzip-compressed when the browser asks, past the Host and
Origin guard the way a browser asks for module scripts; and nothing else from the page's
package. The viewer's page at /viser/ (app.relay) is compressed and revalidated the same way."""

from __future__ import annotations

import gzip
from html.parser import HTMLParser
from pathlib import Path

import httpx
import pytest

from app.encoded_files import accepts_gzip
from app.page import MEDIA_TYPES
from app.relay import CLIENT_PAGE
from tests.app.page_files import FRONTEND, page_files, references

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


def test_the_page_preloads_exactly_the_modules_its_entry_module_imports():
    imported, pending = set(), ["main.js"]
    while pending:
        name = pending.pop()
        for ref in references(name, (FRONTEND / name).read_text(encoding="utf-8")):
            if ref not in imported:
                imported.add(ref)
                pending.append(ref)
    parser = _Preloads()
    parser.feed((FRONTEND / "index.html").read_text(encoding="utf-8"))
    assert sorted(parser.preloaded) == sorted(imported)


class _Preloads(HTMLParser):
    """The hrefs of an HTML file's <link rel="modulepreload">."""

    def __init__(self) -> None:
        super().__init__()
        self.preloaded: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        named = {key: value or "" for key, value in attrs}
        if tag == "link" and "modulepreload" in named.get("rel", "").split():
            self.preloaded.append(named["href"])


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


def _raw_get(srv, path: str, **headers: str) -> tuple[httpx.Response, bytes]:
    """GET `path` (Accept-Encoding identity unless `headers` say otherwise): the response and
    its body as sent, not decoded."""
    with httpx.Client(base_url=srv.url, timeout=10.0) as http:
        with http.stream("GET", path, headers={"Accept-Encoding": "identity", **headers}) as response:
            return response, b"".join(response.iter_raw())


def _served(srv, path: str, expected: bytes, what: str) -> None:
    """`path` comes gzip-compressed to a browser that asks for it and whole to one that does
    not, the same content either way; an ETag from either revalidates to a bodiless 304."""
    zipped, zipped_body = _raw_get(srv, path, **{"Accept-Encoding": "gzip, deflate, br, zstd"})
    assert zipped.status_code == 200, what
    assert zipped.headers["content-encoding"] == "gzip", what
    assert gzip.decompress(zipped_body) == expected, what
    assert int(zipped.headers["content-length"]) == len(zipped_body) < len(expected), what
    plain, plain_body = _raw_get(srv, path)
    assert plain.status_code == 200 and "content-encoding" not in plain.headers and plain_body == expected, what
    for response in (zipped, plain):
        assert response.headers["cache-control"] == "no-cache", what
        assert response.headers["vary"] == "Accept-Encoding", what
        for encoding in ("gzip", "identity"):
            again, body = _raw_get(srv, path, **{"Accept-Encoding": encoding, "If-None-Match": response.headers["etag"]})
            assert again.status_code == 304 and body == b"", what
            assert again.headers["cache-control"] == "no-cache", what
    assert zipped.headers["etag"] != plain.headers["etag"], "each encoding names its own representation"


@pytest.mark.parametrize("name", [name for name in FILES if Path(name).suffix in (".html", ".js", ".css")])
def test_each_page_text_file_is_compressed_when_asked_and_revalidated(srv, name):
    _served(srv, _url_path(name), (FRONTEND / name).read_bytes(), name)


def test_the_viewer_page_is_compressed_when_asked_and_revalidated(srv):
    _served(srv, "viser/", CLIENT_PAGE.read_bytes(), "/viser/")


def test_a_changed_etag_gets_the_whole_file_again(srv):
    response, body = _raw_get(srv, "viser/", **{"Accept-Encoding": "gzip", "If-None-Match": '"not-this-one"'})
    assert response.status_code == 200 and gzip.decompress(body) == CLIENT_PAGE.read_bytes()


@pytest.mark.parametrize(("accept_encoding", "gzip_ok"), [
    ("gzip, deflate, br, zstd", True),
    ("br;q=1.0, gzip;q=0.8", True),
    ("*", True),
    ("x-gzip", True),
    ("identity", False),
    ("gzip;q=0", False),
    ("*;q=0.5, gzip;q=0", False),
    ("", False),
    (None, False),
])
def test_gzip_is_used_only_when_the_browser_accepts_it(accept_encoding, gzip_ok):
    assert accepts_gzip(accept_encoding) is gzip_ok
