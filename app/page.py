"""The teleop page's files: where the installed package keeps them, and how they are served.

The page is plain HTML, CSS and ES modules with no build step, shipped as the package data of
`frontend_assets`, so a wheel installed anywhere serves it (not only an editable checkout).
Without a build step no file name carries a content hash, so every file is served with
`Cache-Control: no-cache` and its ETag: the browser asks again on each load and gets a 304
while the file is unchanged, and an updated module is seen at once. Text files go gzip-compressed
to a browser that accepts it (app.encoded_files).
"""

from __future__ import annotations

import importlib.resources
import importlib.util
import os
import stat
from pathlib import Path

from starlette.datastructures import Headers
from starlette.responses import Response
from starlette.staticfiles import StaticFiles
from starlette.types import Scope

from .encoded_files import EncodedFiles

#: The package that holds the page's files.
PACKAGE = "frontend_assets"
#: What the page is made of, by file suffix, and the media type each is served as. ES modules
#: must be a JavaScript type (browsers refuse a module script served as anything else), and
#: Python's own table says application/javascript on 3.11 where no /etc/mime.types overrides it.
#: Any other file in the package (its __init__.py) is not served.
MEDIA_TYPES = {
    ".html": "text/html",
    ".js": "text/javascript",
    ".css": "text/css",
    ".svg": "image/svg+xml",
    ".png": "image/png",
    ".ico": "image/x-icon",
}
#: Revalidate on every load (see the module doc).
CACHE_CONTROL = "no-cache"


def frontend_dir() -> Path | None:
    """The directory of the installed `frontend_assets` package holding index.html; None when
    the package is not installed or has no page (a wheel is always unpacked, so it is a real
    directory)."""
    if importlib.util.find_spec(PACKAGE) is None:
        return None
    root = importlib.resources.files(PACKAGE)
    if not isinstance(root, Path) or not (root / "index.html").is_file():
        return None
    return root


class PageFiles(StaticFiles):
    """StaticFiles for the page: only the suffixes of MEDIA_TYPES, each with its media type,
    `Cache-Control: no-cache` and an ETag (a matching If-None-Match is a 304), gzip-compressed
    when the browser accepts it."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._encoded = EncodedFiles()

    def lookup_path(self, path: str) -> tuple[str, os.stat_result | None]:
        full_path, stat_result = super().lookup_path(path)
        if stat_result is not None and stat.S_ISREG(stat_result.st_mode) and Path(full_path).suffix not in MEDIA_TYPES:
            return "", None
        return full_path, stat_result

    def file_response(
        self, full_path: str | os.PathLike[str], stat_result: os.stat_result, scope: Scope, status_code: int = 200
    ) -> Response:
        return self._encoded.response(
            full_path,
            Headers(scope=scope),
            media_type=MEDIA_TYPES.get(Path(full_path).suffix),
            cache_control=CACHE_CONTROL,
            stat_result=stat_result,
            status_code=status_code,
        )

