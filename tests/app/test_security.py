"""The Host and Origin guard (app.guard) against real server processes: a foreign Host (DNS
rebinding) is refused on every request and WebSocket handshake; a foreign Origin (another web
page in the operator's browser) is refused on every WebSocket handshake and every changing
request, so nothing moves; the server's own origins, requests without an Origin and the
configured extras pass; the e-stop takes any Origin (stopping is always safe).

A few pure checks at the end: the configured names are validated, and the address a connection
arrived at counts as a name on a wildcard bind.
"""

from __future__ import annotations

import asyncio
import re
import socket
import subprocess
import sys
import urllib.error
import urllib.parse
import urllib.request

import pytest
import viser
import websockets.sync.client
from pydantic import ValidationError
from websockets.exceptions import InvalidStatus

from app.guard import HostOriginGuard, normalize_host, normalize_origin
from app.settings import Settings

SUBPROTOCOL = f"viser-v{viser.__version__}"
EVIL = "http://evil.example"
#: A "simple request" (no preflight): a browser sends it cross-site without asking.
SIMPLE = {"Content-Type": "text/plain"}
#: The pose the tests put the rover at before trying to reset it from a foreign page [m, m, rad].
PARKED = {"x": 1.0, "y": -0.5, "yaw": 0.5}
#: How close the pose must stay to PARKED to count as untouched [m].
POSE_TOLERANCE = 0.02
#: A dashboard on another origin, and a LAN name, configured on the second server.
DASHBOARD = "http://dashboard.lan:3000"
LAN_NAME = "rover.lan"


def port_of(server) -> int:
    return urllib.parse.urlsplit(server.url).port


def refused_handshake(url: str, **kwargs) -> InvalidStatus:
    """The refusal of a WebSocket handshake (fails if the socket opens)."""
    with pytest.raises(InvalidStatus) as refused:
        websockets.sync.client.connect(url, open_timeout=10, **kwargs).close()
    return refused.value


def rebinding_handshake(server, path: str, name: str, **kwargs) -> InvalidStatus:
    """A handshake to the server's own address under a foreign name, as a DNS-rebinding page
    makes it: the TCP connection goes to 127.0.0.1, the Host header says `name`."""
    sock = socket.create_connection(("127.0.0.1", port_of(server)), timeout=10)
    return refused_handshake(f"ws://{name}:{port_of(server)}/{path}", sock=sock, **kwargs)


def no_motion(state: dict) -> bool:
    return state["command"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0} and all(w["speed_goal"] == 0.0 for w in state["wheels"])


def parked(state: dict) -> bool:
    pose = state["truth_pose"]
    return pose is not None and abs(pose["x"] - PARKED["x"]) < POSE_TOLERANCE and abs(pose["y"] - PARKED["y"]) < POSE_TOLERANCE


# -- Host: DNS rebinding ------------------------------------------------------------------------


@pytest.mark.parametrize("path", ["", "api/state", "viser/", "docs", "main.js"])
def test_a_foreign_host_is_refused_on_every_get(srv, path):
    with srv.client(headers={"Host": f"evil.example:{port_of(srv)}"}) as http:
        response = http.get(path)
    assert response.status_code == 403
    detail = response.json()["detail"]
    assert f"evil.example:{port_of(srv)}" in detail and "--allowed-host" in detail


def test_a_foreign_host_cannot_change_anything(srv):
    with srv.client() as http:
        assert http.post("api/estop").json()["estop"] is True
    with srv.client(headers={"Host": f"evil.example:{port_of(srv)}"}) as http:
        assert srv.release(http).status_code == 403
        for path in ("api/reset", "api/estop"):
            assert http.post(path).status_code == 403, path
        assert http.post("api/command", json={"vx": 0.2}).status_code == 403
    state = srv.later_state()
    assert state["estop"] is True and no_motion(state)


@pytest.mark.parametrize("path", ["api/teleop", "viser"])
def test_a_foreign_host_is_refused_on_the_websocket_handshake(srv, path):
    refusal = rebinding_handshake(srv, path, "evil.example", subprotocols=[SUBPROTOCOL])
    assert refusal.response.status_code == 403
    assert b"--allowed-host" in refusal.response.body


@pytest.mark.parametrize("host", ["127.0.0.1:{other}", "localhost:{other}", "localhost.:{port}", "0.0.0.0:{port}"])
def test_loopback_names_count_only_with_the_bound_port(srv, host):
    port = port_of(srv)
    with srv.client(headers={"Host": host.format(port=port, other=port + 1 if port < 65535 else port - 1)}) as http:
        assert http.get("api/health").status_code == 403


@pytest.mark.parametrize("name", ["127.0.0.1", "localhost", "[::1]", "LocalHost"])
def test_the_servers_own_names_are_served(srv, name):
    with srv.client(headers={"Host": f"{name}:{port_of(srv)}"}) as http:
        assert http.get("api/health").json()["status"] == "ok"


# -- Origin: another page in the operator's browser ---------------------------------------------


@pytest.mark.parametrize("origin", [EVIL, "null", "https://127.0.0.1.evil.example"])
def test_a_foreign_origin_cannot_release_the_estop(srv, origin):
    with srv.client() as http:
        assert http.post("api/estop").json()["estop"] is True
        # A body-less text/plain POST: the browser sends it cross-site without a preflight.
        generation = srv.state()["estop_generation"]
        response = http.post("api/estop/release", params={"generation": generation}, headers={"Origin": origin, **SIMPLE})
        assert response.status_code == 403
        assert "Origin" in response.json()["detail"] and origin in response.json()["detail"]
    assert srv.state()["estop"] is True


def test_a_foreign_origin_cannot_reset_the_rover(srv):
    with srv.client() as http:
        assert http.post("api/reset", json=PARKED).status_code == 202
        srv.wait_state(parked)
        response = http.post("api/reset", headers={"Origin": EVIL, **SIMPLE})
        assert response.status_code == 403
        assert response.json()["detail"] == f"Origin {EVIL} is not allowed; add it with --allowed-origin"
        assert http.post("api/reset", headers={"Origin": "null", **SIMPLE}).status_code == 403
    assert parked(srv.state())


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [
        ("POST", "api/command", {"vx": 0.3, "duration": 2.0}),
        ("PUT", "api/mode", {"mode": "in_place"}),
        ("PUT", "api/limits", {"max_linear": 1.0, "max_angular": 3.0}),
        ("POST", "api/arm", None),
        ("POST", "api/traces/clear", None),
    ],
)
def test_a_foreign_origin_cannot_drive_or_configure(srv, method, path, body):
    with srv.client(headers={"Origin": EVIL}) as http:
        response = http.request(method, path, json=body)
    assert response.status_code == 403 and "--allowed-origin" in response.json()["detail"]
    state = srv.later_state()
    assert no_motion(state) and state["mode"] == "symmetric_ackermann"


@pytest.mark.parametrize("origin", [EVIL, "null", "http://localhost:1", "file://"])
@pytest.mark.parametrize("path", ["api/teleop", "viser"])
def test_a_foreign_origin_websocket_is_refused(srv, path, origin):
    refusal = refused_handshake(srv.ws_url + path, origin=origin, subprotocols=[SUBPROTOCOL])
    assert refusal.response.status_code == 403
    assert b"Origin" in refusal.response.body


def test_a_foreign_origin_may_latch_the_estop(srv):
    """The documented choice: stopping is always safe, so POST /api/estop takes any Origin
    (the Host must still be ours); releasing it does not."""
    with srv.client(headers={"Origin": EVIL, **SIMPLE}) as http:
        assert http.post("api/estop").json()["estop"] is True
        assert srv.release(http).status_code == 403
    assert srv.state()["estop"] is True
    with srv.client(headers={"Origin": EVIL, "Host": f"evil.example:{port_of(srv)}"}) as http:
        assert http.post("api/estop").status_code == 403


# -- what keeps working -------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["127.0.0.1", "localhost"])
def test_the_servers_own_origins_change_things_and_open_the_sockets(srv, teleop_factory, name):
    """Both loopback forms: the page loads the viewer cross-site (127.0.0.1 <-> localhost)."""
    origin = f"http://{name}:{port_of(srv)}"
    with srv.client(headers={"Origin": origin}) as http:
        assert http.post("api/estop").json()["estop"] is True
        assert srv.release(http).json()["estop"] is False
        assert http.put("api/mode", json={"mode": "parallel"}).status_code == 200
    client = teleop_factory(srv, headers={"Origin": origin})
    client.take_control()
    with websockets.sync.client.connect(
        srv.ws_url + "viser", origin=origin, subprotocols=[SUBPROTOCOL], open_timeout=10
    ) as ws:
        assert ws.subprotocol == SUBPROTOCOL and isinstance(ws.recv(timeout=10), bytes)


def test_requests_without_an_origin_work_as_before(srv, teleop_factory):
    with srv.client() as http:
        assert http.post("api/estop").status_code == 200
        assert srv.release(http).status_code == 200
        assert http.post("api/command", json={"vx": 0.1}).json()["accepted"] is True
    # The REST caller's lease ends on silence; read it from /api/state (a fresh snapshot), since a
    # new socket's first frame may be a state built before the command took the lease.
    srv.wait_state(lambda s: s["lease_holder"] is None)
    client = teleop_factory(srv)
    client.take_control()


# -- configured extras --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def configured(launch):
    server = launch("--allowed-host", LAN_NAME, "--allowed-host", "10.1.2.3:8443", "--allowed-origin", DASHBOARD)
    yield server
    server.stop()


@pytest.mark.parametrize("host", [f"{LAN_NAME}:{{port}}", LAN_NAME, "10.1.2.3:8443"])
def test_configured_hosts_are_served(configured, host):
    with configured.client(headers={"Host": host.format(port=port_of(configured))}) as http:
        assert http.get("api/health").status_code == 200


@pytest.mark.parametrize("host", [f"{LAN_NAME}:1", "10.1.2.3", "10.1.2.3:{port}", "evil.example:{port}"])
def test_configured_hosts_keep_their_port(configured, host):
    with configured.client(headers={"Host": host.format(port=port_of(configured))}) as http:
        assert http.get("api/health").status_code == 403


@pytest.mark.parametrize("origin", [DASHBOARD, f"https://{LAN_NAME}", f"http://{LAN_NAME}:{{port}}"])
def test_configured_origins_and_the_origins_of_configured_hosts_pass(configured, restore_server, origin):
    restore_server(configured)
    origin = origin.format(port=port_of(configured))
    with configured.client(headers={"Origin": origin}) as http:
        assert http.post("api/estop").status_code == 200
        assert configured.release(http).json()["estop"] is False
    with websockets.sync.client.connect(configured.ws_url + "api/teleop", origin=origin, open_timeout=10) as ws:
        assert '"hello"' in ws.recv(timeout=10)


@pytest.mark.parametrize("origin", ["http://dashboard.lan:3001", "https://dashboard.lan:3000", EVIL])
def test_other_origins_stay_refused_with_extras_configured(configured, origin):
    with configured.client(headers={"Origin": origin}) as http:
        assert configured.release(http).status_code == 403
    assert refused_handshake(configured.ws_url + "api/teleop", origin=origin).response.status_code == 403


# -- settings and the guard on its own ----------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        ("allowed_hosts", ["*"], "wildcards are not supported"),
        ("allowed_hosts", ["*.lan"], "wildcards are not supported"),
        ("allowed_hosts", ["http://rover.lan"], "give the name only"),
        ("allowed_hosts", ["rover.lan:99999"], "1-65535"),
        ("allowed_origins", ["*"], "wildcards are not supported"),
        ("allowed_origins", ["null"], "http://host[:port]"),
        ("allowed_origins", ["rover.lan:3000"], "http://host[:port]"),
        ("allowed_origins", ["http://rover.lan/app"], "scheme://host[:port] only"),
    ],
)
def test_unsafe_or_malformed_extras_are_refused(field, value, named):
    with pytest.raises(ValidationError, match=re.escape(named)):
        Settings(**{field: value})


def test_the_cli_refuses_a_wildcard_host_before_starting():
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", "serve", "--port", "0", "--allowed-host", "*"],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    assert "refusing to start" in result.stderr and "wildcards are not supported" in result.stderr


def test_extras_are_normalised_and_read_comma_separated_from_the_environment(monkeypatch):
    monkeypatch.setenv("ARCHIMEDE_ALLOWED_HOSTS", "Rover.LAN, ::1,10.1.2.3:8443")
    monkeypatch.setenv("ARCHIMEDE_ALLOWED_ORIGINS", "https://Rover.example.org/,http://dashboard.lan:80")
    settings = Settings()
    assert settings.server.allowed_hosts == ["rover.lan", "[::1]", "10.1.2.3:8443"]
    assert settings.server.allowed_origins == ["https://rover.example.org", "http://dashboard.lan"]
    assert normalize_host("[0:0::1]:80") == "[::1]:80" and normalize_origin("HTTPS://x.lan:443") == "https://x.lan"


async def passed(scope, receive, send) -> None:
    """An app that answers 200: the guard let the request through."""
    await send({"type": "http.response.start", "status": 200, "headers": []})


def guard_status(guard: HostOriginGuard, host: str, arrived: tuple[str, int], origin: str | None = None) -> int:
    """The status a POST /api/reset arriving at `arrived` gets from `guard` in front of `passed`."""
    sent: list[dict] = []

    async def send(message):
        sent.append(message)

    headers = [(b"host", host.encode())] + ([(b"origin", origin.encode())] if origin else [])
    scope = {"type": "http", "method": "POST", "path": "/api/reset", "headers": headers, "server": arrived}
    asyncio.run(guard(scope, None, send))
    return sent[0]["status"]


def test_on_a_wildcard_bind_the_address_a_connection_arrived_at_is_a_name():
    """0.0.0.0 itself is no name; the LAN address the kernel says the connection came in on is
    (a rebinding page always uses a name, never an IP literal)."""
    guard = HostOriginGuard(passed, port=8000, bound_host="0.0.0.0")
    lan = ("192.168.1.5", 8000)
    assert guard_status(guard, "192.168.1.5:8000", lan) == 200
    assert guard_status(guard, "192.168.1.5:8000", lan, origin="http://192.168.1.5:8000") == 200
    assert guard_status(guard, "192.168.1.5:8000", lan, origin="http://192.168.1.6:8000") == 403
    assert guard_status(guard, "192.168.1.6:8000", lan) == 403
    assert guard_status(guard, "0.0.0.0:8000", lan) == 403
    assert guard_status(guard, "rover.lan:8000", lan) == 403
    dual_stack = HostOriginGuard(passed, port=8000, bound_host="::")
    assert guard_status(dual_stack, "192.168.1.5:8000", ("::ffff:192.168.1.5", 8000)) == 200
    assert guard_status(dual_stack, "[fe80::1]:8000", ("fe80::1", 8000)) == 200


# -- the private viser port ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def private_viser():
    from app.viser_private import start_private_viser

    server, secret = start_private_viser("test")
    yield server.get_port(), secret
    server.stop()


@pytest.mark.parametrize("origin", [EVIL, None])
def test_the_private_viser_port_refuses_anyone_but_the_relay(private_viser, origin):
    port, _ = private_viser
    refused = refused_handshake(f"ws://127.0.0.1:{port}/", subprotocols=[SUBPROTOCOL], origin=origin)
    assert refused.response.status_code == 403
    with pytest.raises(urllib.error.HTTPError) as page:
        urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10)
    assert page.value.code == 403


def test_the_private_viser_port_serves_the_relay(private_viser):
    from app.viser_private import RELAY_HEADER

    port, secret = private_viser
    refused = refused_handshake(
        f"ws://127.0.0.1:{port}/", subprotocols=[SUBPROTOCOL], additional_headers={RELAY_HEADER: secret + "x"}
    )
    assert refused.response.status_code == 403
    with websockets.sync.client.connect(
        f"ws://127.0.0.1:{port}/", subprotocols=[SUBPROTOCOL], additional_headers={RELAY_HEADER: secret}, open_timeout=10
    ) as socket_:
        assert socket_.subprotocol == SUBPROTOCOL
        assert socket_.recv(timeout=10)  # viser starts sending its scene at once
