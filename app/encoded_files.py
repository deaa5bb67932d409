"""Files as the browser takes them best: gzip-compressed when it accepts gzip, and with an ETag
of their content, so a reload revalidates to a bodiless 304 instead of downloading again.

The teleop page's own files (app.page) and viser's client page at /viser/ (app.relay) are
served this way. None of them has a content hash in its name, so none may be cached without
asking: each keeps the Cache-Control its server gives (no-cache). Each file is read and
compressed once per change (its mtime and size are compared on every request, as StaticFiles
does) and kept in memory with its gzip copy: the page is ~80 kB, viser's client 0.8 MB.

The two encodings of one file have their own ETags (RFC 9110: an ETag names one
representation); If-None-Match with either one is a 304, since the browser then holds the
same content in some encoding it asked for.
"""

from __future__ import annotations

import dataclasses
import gzip
import hashlib
import os
import threading
from pathlib import Path

from starlette.datastructures import Headers
from starlette.responses import Response

#: gzip level: 6 is zlib's default; higher levels gain ~1 % here and cost 2-3x the time.
GZIP_LEVEL = 6
#: Suffixes worth compressing (text); images are compressed already.
COMPRESSIBLE = frozenset({".html", ".js", ".css", ".svg", ".json"})
#: A gzip copy is kept only when it is at most this share of the file (else the browser would
#: spend time inflating for little).
MAX_GZIP_RATIO = 0.95
#: Response headers a 304 repeats (RFC 9110, 15.4.5), as StaticFiles' NotModifiedResponse does.
_NOT_MODIFIED_HEADERS = ("cache-control", "etag", "vary")


@dataclasses.dataclass(frozen=True)
class _Encoded:
    stamp: tuple[int, int]  # (mtime_ns, size) of the file these bytes were read at
    identity: bytes
    gzipped: bytes | None  # None: not worth compressing
    tag: str  # content hash, the base of both ETags


def accepts_gzip(accept_encoding: str | None) -> bool:
    """Whether an Accept-Encoding header value admits gzip (by name or `*`, with q > 0)."""
    if not accept_encoding:
        return False
    weights: dict[str, float] = {}
    for item in accept_encoding.split(","):
        coding, _, params = item.strip().partition(";")
        q = 1.0
        for param in params.split(";"):
            key, _, value = param.strip().partition("=")
            if key.strip().lower() == "q":
                try:
                    q = float(value)
                except ValueError:
                    q = 0.0
        weights[coding.strip().lower()] = q
    return weights.get("gzip", weights.get("x-gzip", weights.get("*", 0.0))) > 0.0


class EncodedFiles:
    """A cache of files with their gzip copies; response() answers one request for one of them."""

    def __init__(self, level: int = GZIP_LEVEL) -> None:
        if not 1 <= level <= 9:
            raise ValueError(f"gzip level must be within 1..9, got {level}")
        self._level = level
        self._files: dict[str, _Encoded] = {}
        self._lock = threading.Lock()

    def _encoded(self, path: str, stat_result: os.stat_result) -> _Encoded:
        stamp = (stat_result.st_mtime_ns, stat_result.st_size)
        with self._lock:
            cached = self._files.get(path)
            if cached is not None and cached.stamp == stamp:
                return cached
            data = Path(path).read_bytes()
            gzipped = None
            if Path(path).suffix in COMPRESSIBLE:
                # mtime=0: the same bytes give the same gzip, whenever and wherever compressed.
                gzipped = gzip.compress(data, compresslevel=self._level, mtime=0)
                if len(gzipped) > MAX_GZIP_RATIO * len(data):
                    gzipped = None
            encoded = _Encoded(stamp, data, gzipped, hashlib.sha256(data).hexdigest()[:20])
            self._files[path] = encoded
            return encoded

    def response(
        self,
        path: str | os.PathLike[str],
        request_headers: Headers,
        *,
        media_type: str | None,
        cache_control: str,
        stat_result: os.stat_result | None = None,
        status_code: int = 200,
        headers: dict[str, str] | None = None,
    ) -> Response:
        """The file at `path` for a request with `request_headers`: gzip when accepted and worth
        it, a 304 when If-None-Match names what the browser has; `headers` are added."""
        path = os.fspath(path)
        encoded = self._encoded(path, stat_result if stat_result is not None else os.stat(path))
        use_gzip = encoded.gzipped is not None and accepts_gzip(request_headers.get("accept-encoding"))
        etag = f'"{encoded.tag}-gzip"' if use_gzip else f'"{encoded.tag}"'
        out = {"cache-control": cache_control, "etag": etag, **(headers or {})}
        if encoded.gzipped is not None:
            out["vary"] = "Accept-Encoding"
        if _names(request_headers.get("if-none-match"), encoded.tag):
            return Response(status_code=304, headers={k: v for k, v in out.items() if k in _NOT_MODIFIED_HEADERS})
        if use_gzip:
            out["content-encoding"] = "gzip"
        return Response(encoded.gzipped if use_gzip else encoded.identity, status_code, out, media_type)


def _names(if_none_match: str | None, tag: str) -> bool:
    """Whether an If-None-Match header value names either encoding of content `tag` (or `*`)."""
    if not if_none_match:
        return False
    if if_none_match.strip() == "*":
        return True
    given = {item.strip().removeprefix("W/") for item in if_none_match.split(",")}
    return bool(given & {f'"{tag}"', f'"{tag}-gzip"'})
