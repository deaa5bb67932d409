"""The bound on expensive requests (issue 20): a motion preview, ICR regions or a recording's
analysis costs milliseconds to seconds of work, a GET needs neither the Origin check nor the
token, and any web page can send one with a no-cors request. So each client has one such
request in flight at a time, and the server a few in all; another one is refused at once
(429, or 503 when the server's share is taken), with Retry-After, before routing or validation.
An analysis is its own kind with wider bounds: it runs in the analysis worker's process, off
this one's interpreter, a report is made once per file and shared by every request for it, and
the page asks for a report while its plots load; its files (plots, tables) are not bounded, since
they are served from that one report.

A client is the connection's address and where the request comes from: a browser marks a
request another site's page makes with `Sec-Fetch-Site: cross-site` (or same-site), and older
browsers still name that page in `Origin`. The operator's own page (same-origin, no Origin on a
GET) and a hostile page in the same browser are then two clients, so the page cannot take the
operator's slot, and foreign requests together may hold at most FOREIGN_TOTAL of the TOTAL
slots, so other sites' pages cannot take the server's.

One in flight does not bound a rate: a client whose computation is answered can ask again at
once, and a loop of 2.4 ms previews would keep this interpreter busy. So a client other than the
machine's own same-origin one (a loopback address, no other site's page) starts at most
COMPUTE_RATE_HZ computations a second (a bucket of COMPUTE_BURST). A client refused again and
again waits for its refusals (app.tarpit).
"""

from __future__ import annotations

import ipaddress
import json
import re
import time
from collections import OrderedDict
from collections.abc import Callable

from starlette.types import ASGIApp, Receive, Scope, Send

from .tarpit import MAX_CLIENTS, Tarpit

#: The expensive requests: (method, path pattern, kind).
EXPENSIVE = (
    ("GET", re.compile(r"/api/preview"), "compute"),
    ("GET", re.compile(r"/api/regions"), "compute"),
    ("POST", re.compile(r"/api/regions"), "compute"),
    ("GET", re.compile(r"/api/recordings/[^/]+/analysis"), "analysis"),
)
#: Expensive requests in flight: per client, in all, and from other sites' pages in all; for
#: the computations made on this process's interpreter (PER_CLIENT, TOTAL, FOREIGN_TOTAL) and
#: for the analyses made in the worker's (ANALYSIS_*).
PER_CLIENT = 1
TOTAL = 4
FOREIGN_TOTAL = 2
ANALYSIS_PER_CLIENT = 4
ANALYSIS_TOTAL = 8
ANALYSIS_FOREIGN_TOTAL = 2
#: Computations a client other than the local same-origin one may start per second, and at once.
COMPUTE_RATE_HZ = 10.0
COMPUTE_BURST = 10.0
#: What a refusal asks the client to wait [s].
RETRY_AFTER_S = 1
#: Sec-Fetch-Site values of a request another site's page made.
FOREIGN_SITES = frozenset({b"cross-site", b"same-site"})


def expensive(method: str, path: str) -> str | None:
    """The kind of an expensive request ("compute" or "analysis"), None for any other."""
    return next((kind for m, pattern, kind in EXPENSIVE if method == m and pattern.fullmatch(path)), None)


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


def rate_bounded(key: tuple[str, bytes]) -> bool:
    """Whether the computation rate bound applies: to every client but a loopback address with no
    other site's page behind the request (the operator's own tools and page on this machine)."""
    host, site = key
    try:
        local = ipaddress.ip_address(host).is_loopback
    except ValueError:
        local = host == "localhost"
    return site != b"" or not local


class RateBuckets:
    """A token bucket per client: `take(key)` is False when the client has used its rate."""

    def __init__(self, rate_hz: float, burst: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.rate_hz, self.burst, self._clock = rate_hz, burst, clock
        self._buckets: OrderedDict[tuple[str, bytes], tuple[float, float]] = OrderedDict()  # key -> (tokens, when)

    def take(self, key: tuple[str, bytes]) -> bool:
        now = self._clock()
        tokens, then = self._buckets.pop(key, (self.burst, now))
        tokens = min(self.burst, tokens + (now - then) * self.rate_hz)
        allowed = tokens >= 1.0
        self._buckets[key] = (tokens - 1.0 if allowed else tokens, now)
        if len(self._buckets) > MAX_CLIENTS:
            self._buckets.popitem(last=False)
        return allowed


class ExpensiveLimit:
    """Pure-ASGI middleware: expensive requests beyond the bounds get 429/503 at once.
    per_client, total, foreign_total: the computations' bounds (the analyses' are ANALYSIS_*)."""

    def __init__(self, app: ASGIApp, per_client: int = PER_CLIENT, total: int = TOTAL,
                 foreign_total: int = FOREIGN_TOTAL, tarpit: Tarpit | None = None,
                 rate: RateBuckets | None = None) -> None:
        self.app = app
        self._tarpit = tarpit if tarpit is not None else Tarpit()
        self._rate = rate if rate is not None else RateBuckets(COMPUTE_RATE_HZ, COMPUTE_BURST)
        self._bounds = {
            "compute": (per_client, total, foreign_total),
            "analysis": (ANALYSIS_PER_CLIENT, ANALYSIS_TOTAL, ANALYSIS_FOREIGN_TOTAL),
        }
        # Touched only on the event loop: no lock needed. Keyed by kind, then client.
        self._in_flight: dict[str, dict[tuple[str, bytes], int]] = {kind: {} for kind in self._bounds}
        self._count = dict.fromkeys(self._bounds, 0)
        self._foreign = dict.fromkeys(self._bounds, 0)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = expensive(scope["method"], scope["path"]) if scope["type"] == "http" else None
        if kind is None:
            await self.app(scope, receive, send)
            return
        key = client_key(scope)
        foreign = key[1] != b""
        problem = self._problem(kind, key, foreign)
        # The rate and the tarpit count by address (and, for the rate, foreign or not), not by
        # the page's Origin: a script could send another Origin with each request.
        rate_key = (key[0], b"foreign" if foreign else b"")
        if problem is None and kind == "compute" and rate_bounded(key) and not self._rate.take(rate_key):
            problem = 429, (f"this client asked for more than {COMPUTE_RATE_HZ:g} previews or regions a second; "
                            f"retry after {RETRY_AFTER_S} s")
        if problem is not None:
            await self._tarpit.hold(key[0])
            await _refuse(send, *problem)
            return
        clients = self._in_flight[kind]
        clients[key] = clients.get(key, 0) + 1
        self._count[kind] += 1
        self._foreign[kind] += foreign
        try:
            await self.app(scope, receive, send)
        finally:
            left = clients[key] - 1
            if left:
                clients[key] = left
            else:
                del clients[key]
            self._count[kind] -= 1
            self._foreign[kind] -= foreign

    def _problem(self, kind: str, key: tuple[str, bytes], foreign: bool) -> tuple[int, str] | None:
        per_client, total, foreign_total = self._bounds[kind]
        what = "preview or regions" if kind == "compute" else "analysis"
        if self._in_flight[kind].get(key, 0) >= per_client:
            return 429, (f"this client already has {per_client} {what} request(s) in flight; "
                         f"wait for an answer (retry after {RETRY_AFTER_S} s)")
        if self._count[kind] >= total or (foreign and self._foreign[kind] >= foreign_total):
            return 503, (f"the server is computing as many {what} requests as it allows; "
                         f"retry after {RETRY_AFTER_S} s")
        return None

    @property
    def in_flight(self) -> int:
        return sum(self._count.values())


async def _refuse(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({
        "type": "http.response.start",
        "status": status,
        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                    (b"retry-after", str(RETRY_AFTER_S).encode())],
    })
    await send({"type": "http.response.body", "body": body})
