"""Web load cannot stall the control loop (issue 20): expensive requests are bounded per client
(app.limits), and the server's collector is frozen and tuned after start-up (app.collector).
Behaviour only; the timing is `archimede bench hostile`'s."""

from __future__ import annotations

import asyncio
import gc
import sys

from app import collector as collector_module
from app import limits
from app.limits import ExpensiveLimit
from app.server import create_app
from app.settings import Settings

DEADLINE = 30.0


class _HeldApp:
    """An ASGI app that holds each request open until `release` is set, so a request can be in
    flight for as long as the test needs; `entered` counts the requests it has started."""

    def __init__(self) -> None:
        self.release = asyncio.Event()
        self.entered = asyncio.Queue()

    async def __call__(self, scope, receive, send) -> None:
        await self.entered.put(scope["client"][0])
        await self.release.wait()
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"{}"})


async def _request(app, host: str, path: str = "/api/preview", method: str = "GET",
                   headers: list[tuple[bytes, bytes]] = ()) -> tuple[int, dict]:
    """Send one request through `app`; (status, response headers)."""
    scope = {"type": "http", "method": method, "path": path, "headers": list(headers), "client": (host, 50000),
             "query_string": b""}
    answer: dict = {}

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message):
        if message["type"] == "http.response.start":
            answer["status"] = message["status"]
            answer["headers"] = dict(message["headers"])

    await app(scope, receive, send)
    return answer["status"], answer["headers"]


def test_a_second_expensive_request_of_a_client_is_refused_at_once_while_another_client_is_served():
    async def scenario() -> None:
        inner = _HeldApp()
        limit = ExpensiveLimit(inner)
        first = asyncio.create_task(_request(limit, "127.0.0.1"))
        assert await asyncio.wait_for(inner.entered.get(), DEADLINE) == "127.0.0.1"

        # The same client again, any computing route: refused without waiting for the first.
        for path, method in (("/api/preview", "GET"), ("/api/regions", "POST"), ("/api/regions", "GET")):
            status, headers = await asyncio.wait_for(_request(limit, "127.0.0.1", path, method), DEADLINE)
            assert status == 429 and headers[b"retry-after"] == b"1", (path, status)

        # Another client's request is served meanwhile, and so is a hostile page's in the same
        # browser: it is not the operator's own page, so it cannot take the operator's slot.
        other = asyncio.create_task(_request(limit, "127.0.0.2"))
        assert await asyncio.wait_for(inner.entered.get(), DEADLINE) == "127.0.0.2"
        hostile = asyncio.create_task(_request(limit, "127.0.0.1", headers=[(b"sec-fetch-site", b"cross-site")]))
        assert await asyncio.wait_for(inner.entered.get(), DEADLINE) == "127.0.0.1"
        # ... which has a slot of its own, bounded too.
        status, _ = await _request(limit, "127.0.0.1", headers=[(b"sec-fetch-site", b"cross-site")])
        assert status == 429
        # A cheap request of a busy client is not bounded.
        state = asyncio.create_task(_request(limit, "127.0.0.1", path="/api/state"))
        assert await asyncio.wait_for(inner.entered.get(), DEADLINE) == "127.0.0.1"

        inner.release.set()
        results = await asyncio.wait_for(asyncio.gather(first, other, hostile, state), DEADLINE)
        assert [status for status, _ in results] == [200, 200, 200, 200]
        # Its request answered, the client may ask again.
        assert (await asyncio.wait_for(_request(limit, "127.0.0.1"), DEADLINE))[0] == 200

    asyncio.run(scenario())


def test_analyses_are_bounded_apart_from_the_computations_and_their_files_not_at_all():
    """An analysis runs in the worker's process and is shared by every request for its file: a
    client may have ANALYSIS_PER_CLIENT in flight beside its preview, then is refused; the
    report's plots and tables are served from that report, unbounded."""
    async def scenario() -> None:
        inner = _HeldApp()
        limit = ExpensiveLimit(inner)
        held = [asyncio.create_task(_request(limit, "127.0.0.1"))]  # a preview
        await asyncio.wait_for(inner.entered.get(), DEADLINE)
        for _ in range(limits.ANALYSIS_PER_CLIENT):
            held.append(asyncio.create_task(_request(limit, "127.0.0.1", "/api/recordings/a.mcap/analysis")))
            await asyncio.wait_for(inner.entered.get(), DEADLINE)
        status, _ = await _request(limit, "127.0.0.1", "/api/recordings/b.mcap/analysis")
        assert status == 429
        held.append(asyncio.create_task(_request(limit, "127.0.0.1", "/api/recordings/a.mcap/analysis/plot.png")))
        await asyncio.wait_for(inner.entered.get(), DEADLINE)
        inner.release.set()
        assert {s for s, _ in await asyncio.wait_for(asyncio.gather(*held), DEADLINE)} == {200}

    asyncio.run(scenario())


def test_foreign_pages_together_cannot_take_every_slot_of_the_server():
    async def scenario() -> None:
        inner = _HeldApp()
        limit = ExpensiveLimit(inner, per_client=1, total=4, foreign_total=2)
        held = []
        for host in ("127.0.0.1", "127.0.0.2"):
            held.append(asyncio.create_task(_request(limit, host, headers=[(b"origin", b"http://hostile.example")])))
            await asyncio.wait_for(inner.entered.get(), DEADLINE)
        status, headers = await _request(limit, "127.0.0.3", headers=[(b"sec-fetch-site", b"cross-site")])
        assert status == 503 and headers[b"retry-after"] == b"1"
        held.append(asyncio.create_task(_request(limit, "127.0.0.3")))  # the operator's own page still gets one
        await asyncio.wait_for(inner.entered.get(), DEADLINE)
        inner.release.set()
        assert [s for s, _ in await asyncio.wait_for(asyncio.gather(*held), DEADLINE)] == [200, 200, 200]

    asyncio.run(scenario())


def test_the_server_puts_the_bound_in_front_of_its_routes():
    app = create_app(Settings(), port=8000)
    assert any(middleware.cls is ExpensiveLimit for middleware in app.user_middleware)


def test_the_collector_is_frozen_and_tuned_once_the_server_is_up(launch):
    server = launch()
    try:
        with server.client() as http:
            collector = http.get("api/diagnostics").json()["collector"]
    finally:
        server.stop()
    assert collector["frozen_objects"] > 0
    assert collector["thresholds"] == list(collector_module.THRESHOLDS)
    assert collector["switch_interval_s"] == collector_module.SWITCH_INTERVAL
    assert len(collector["collections"]) == 3 and len(collector["longest_pause_s"]) == 3


def test_stopping_the_collector_gives_the_process_back_its_settings():
    thresholds, interval = gc.get_threshold(), sys.getswitchinterval()
    tuned = collector_module.Collector(thresholds=(900, 30, 200), switch_interval=0.002)
    tuned.start()
    try:
        assert gc.get_freeze_count() > 0 and gc.get_threshold() == (900, 30, 200)
        assert sys.getswitchinterval() == 0.002
        gc.collect()
        assert tuned.watch.report()["collections"][2] >= 1  # the watch saw the full collection
    finally:
        tuned.stop()
    assert gc.get_threshold() == thresholds and sys.getswitchinterval() == interval
    assert gc.get_freeze_count() == 0
