"""Refusals that cost a flooder its time (app.tarpit), and the rate bound on computations
(app.limits.RateBuckets): behaviour on clocks the tests move, no timing."""

from __future__ import annotations

import asyncio

import pytest

from app.guard import HostOriginGuard
from app.limits import COMPUTE_BURST, ExpensiveLimit, RateBuckets, rate_bounded
from app.tarpit import MAX_CLIENTS, Tarpit
from tests.app.test_load_limits import _HeldApp, _request


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_client_refused_again_and_again_waits_and_one_refused_now_and_then_does_not():
    clock = Clock()
    tarpit = Tarpit(free=3, window_s=1.0, hold_s=0.5, clock=clock)
    assert [tarpit.delay("flood") for _ in range(5)] == [0.0, 0.0, 0.0, 0.5, 0.5]
    assert tarpit.delay("person") == 0.0  # another client counts apart
    clock.now += 1.0  # a new window
    assert tarpit.delay("flood") == 0.0


def test_the_tarpit_remembers_a_bounded_number_of_clients():
    tarpit = Tarpit(free=0, hold_s=1.0, clock=Clock())
    assert tarpit.delay("first") == 1.0
    for k in range(MAX_CLIENTS):
        tarpit.delay(k)
    assert tarpit.delay("first") == 1.0  # forgotten, then counted anew: its first refusal is over `free`
    assert len(tarpit._clients) <= MAX_CLIENTS


@pytest.mark.parametrize("bad", [(-1, 1.0, 1.0), (1, 0.0, 1.0), (1, 1.0, -1.0)])
def test_a_bad_tarpit_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="window_s"):
        Tarpit(*bad)


def test_the_rate_bound_spares_the_machine_s_own_same_origin_client_only():
    assert not rate_bounded(("127.0.0.1", b"")) and not rate_bounded(("::1", b""))
    assert rate_bounded(("127.0.0.1", b"cross-site")) and rate_bounded(("192.168.1.20", b""))


def test_a_bucket_gives_its_burst_then_its_rate():
    clock = Clock()
    bucket = RateBuckets(rate_hz=10.0, burst=3.0, clock=clock)
    assert [bucket.take(("a", b"")) for _ in range(4)] == [True, True, True, False]
    clock.now += 0.15  # one token back (and a half)
    assert [bucket.take(("a", b"")) for _ in range(2)] == [True, False]
    assert bucket.take(("b", b""))  # another client's own bucket


def test_a_foreign_page_s_computations_are_bounded_in_rate_and_the_operator_s_are_not():
    async def scenario() -> list[int]:
        inner = _HeldApp()
        inner.release.set()  # every request answered at once: only the rate can bound them
        limit = ExpensiveLimit(inner, tarpit=Tarpit(hold_s=0.0))
        foreign = [(b"sec-fetch-site", b"cross-site")]
        statuses = [(await _request(limit, "127.0.0.1", headers=foreign))[0] for _ in range(int(COMPUTE_BURST) + 2)]
        own = [(await _request(limit, "127.0.0.1"))[0] for _ in range(int(COMPUTE_BURST) + 2)]
        return statuses + own

    statuses = asyncio.run(scenario())
    burst = int(COMPUTE_BURST)
    assert statuses[:burst] == [200] * burst and 429 in statuses[burst:burst + 2]
    assert statuses[burst + 2:] == [200] * (burst + 2)


def test_a_client_that_changes_its_origin_each_time_still_has_one_rate():
    async def scenario() -> list[int]:
        inner = _HeldApp()
        inner.release.set()
        limit = ExpensiveLimit(inner, tarpit=Tarpit(hold_s=0.0))
        statuses = []
        for k in range(int(COMPUTE_BURST) + 2):
            origin = [(b"origin", f"http://page{k}.example".encode())]
            statuses.append((await _request(limit, "192.168.1.20", headers=origin))[0])
        return statuses

    statuses = asyncio.run(scenario())
    assert 429 in statuses[int(COMPUTE_BURST):]


class CountingTarpit(Tarpit):
    def __init__(self) -> None:
        super().__init__(hold_s=0.0)
        self.keys: list = []

    def delay(self, key) -> float:
        self.keys.append(key)
        return super().delay(key)


def test_the_guard_and_the_bound_count_their_refusals_in_the_tarpit():
    async def scenario(app, **kwargs) -> int:
        return (await _request(app, "127.0.0.1", **kwargs))[0]

    guard_pit, limit_pit = CountingTarpit(), CountingTarpit()
    inner = _HeldApp()
    inner.release.set()
    guard = HostOriginGuard(inner, port=8000, bound_host="127.0.0.1", tarpit=guard_pit)
    evil = [(b"host", b"127.0.0.1:8000"), (b"origin", b"http://evil.example")]
    assert asyncio.run(scenario(guard, path="/api/reset", method="POST", headers=evil)) == 403
    assert guard_pit.keys == ["127.0.0.1"]
    assert asyncio.run(scenario(guard, path="/api/state", headers=[(b"host", b"127.0.0.1:8000")])) == 200
    assert len(guard_pit.keys) == 1  # an answered request is no refusal

    held = _HeldApp()  # one preview in flight, the second refused
    limit = ExpensiveLimit(held, tarpit=limit_pit)

    async def two() -> int:
        first = asyncio.create_task(_request(limit, "127.0.0.1"))
        await held.entered.get()
        status = (await _request(limit, "127.0.0.1"))[0]
        held.release.set()
        await first
        return status

    assert asyncio.run(two()) == 429 and limit_pit.keys == ["127.0.0.1"]
