"""The bound on expensive requests (issue 20): a motion preview, ICR regions or a recording's
analysis costs milliseconds to seconds of work, a GET needs neither the Origin check nor the
token, and any web page can send one with a no-cors request. So each client has one such
request in flight at a time, and the server a few in all; another one is refused at once
(429, or 503 when the server's share is taken), with Retry-After, before routing or validation.

A client is the connection's address and where the request comes from: a browser marks a
request another site's page makes with `Sec-Fetch-Site: cross-site` (or same-site), and older
browsers still name that page in `Origin`. The operator's own page (same-origin, no Origin on a
GET) and a hostile page in the same browser are then two clients, so the page cannot take the
operator's slot, and foreign requests together may hold at most FOREIGN_TOTAL of the TOTAL
slots, so other sites' pages cannot take the server's.
"""

from __future__ import annotations

import json
import re

from starlette.types import ASGIApp, Receive, Scope, Send

#: The expensive requests: (method, path pattern).
EXPENSIVE = (
    ("GET", re.compile(r"/api/preview")),
    ("GET", re.compile(r"/api/regions")),
    ("POST", re.compile(r"/api/regions")),
    ("GET", re.compile(r"/api/recordings/[^/]+/analysis(/[^/]+)?")),
)
#: Expensive requests in flight: per client, in all, and from other sites' pages in all.
PER_CLIENT = 1
TOTAL = 4
FOREIGN_TOTAL = 2
#: What a refusal asks the client to wait [s].
RETRY_AFTER_S = 1
#: Sec-Fetch-Site values of a request another site's page made.
FOREIGN_SITES = frozenset({b"cross-site", b"same-site"})


def expensive(method: str, path: str) -> bool:
    return any(method == m and pattern.fullmatch(path) for m, pattern in EXPENSIVE)


def client_key(scope: Scope) -> tuple[str, bytes]:
    """(the connection's address, b"" for a request of no other site, else what names the site)."""
    host = scope["client"][0] if scope.get("client") else "unknown"
    site = origin = None
    for name, value in scope["headers"]:
        if name == b"sec-fetch-site":
            site = value
        elif name == b"origin":
            origin = value
    if site in FOREIGN_SITES:
        return host, b"cross-site"
    if site is None and origin is not None:
        return host, b"origin:" + origin  # a browser without Fetch Metadata: one client per page origin
    return host, b""


class ExpensiveLimit:
    """Pure-ASGI middleware: expensive requests beyond the bounds get 429/503 at once."""

    def __init__(self, app: ASGIApp, per_client: int = PER_CLIENT, total: int = TOTAL,
                 foreign_total: int = FOREIGN_TOTAL) -> None:
        self.app = app
        self.per_client, self.total, self.foreign_total = per_client, total, foreign_total
        # Touched only on the event loop: no lock needed.
        self._in_flight: dict[tuple[str, bytes], int] = {}
        self._count = 0
        self._foreign = 0

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not expensive(scope["method"], scope["path"]):
            await self.app(scope, receive, send)
            return
        key = client_key(scope)
        foreign = key[1] != b""
        problem = self._problem(key, foreign)
        if problem is not None:
            await _refuse(send, *problem)
            return
        self._in_flight[key] = self._in_flight.get(key, 0) + 1
        self._count += 1
        self._foreign += foreign
        try:
            await self.app(scope, receive, send)
        finally:
            left = self._in_flight[key] - 1
            if left:
                self._in_flight[key] = left
            else:
                del self._in_flight[key]
            self._count -= 1
            self._foreign -= foreign

    def _problem(self, key: tuple[str, bytes], foreign: bool) -> tuple[int, str] | None:
        if self._in_flight.get(key, 0) >= self.per_client:
            return 429, (f"this client already has {self.per_client} preview, regions or analysis request in flight; "
                         f"wait for its answer (retry after {RETRY_AFTER_S} s)")
        if self._count >= self.total or (foreign and self._foreign >= self.foreign_total):
            return 503, (f"the server is computing as many previews, regions and analyses as it allows; "
                         f"retry after {RETRY_AFTER_S} s")
        return None

    @property
    def in_flight(self) -> int:
        return self._count


async def _refuse(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({
        "type": "http.response.start",
        "status": status,
        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                    (b"retry-after", str(RETRY_AFTER_S).encode())],
    })
    await send({"type": "http.response.body", "body": body})
