"""`archimede serve` as a process: the token rules on a server started with --token (driving,
recording, replay), the offline API docs, refused configurations, the CLI's other commands, and
a clean stop on Ctrl-C."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import httpx
import pytest
import websockets.sync.client
from websockets.exceptions import InvalidStatus

from tests.app.conftest import POLL_INTERVAL

TOKEN = "correct-horse-battery"
BEARER = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def guarded(launch, tmp_path_factory):
    recordings = tmp_path_factory.mktemp("guarded-recordings")
    server = launch(env={"ARCHIMEDE_TOKEN": TOKEN, "ARCHIMEDE_RECORDINGS_DIR": str(recordings)})
    yield server
    server.stop()


@pytest.fixture
def token_srv(guarded, restore_server):
    restore_server(guarded, token=TOKEN)
    return guarded


def run_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=60, env=env
    )


@pytest.mark.parametrize(
    ("headers", "params", "status", "named"),
    [
        ({}, {}, 401, "needs the token"),
        ({"Authorization": "Bearer wrong-token-123"}, {}, 403, "invalid token"),
        ({"Authorization": "Basic abc"}, {}, 401, "needs the token"),
        ({}, {"token": "wrong-token-123"}, 403, "invalid token"),
    ],
)
def test_driving_without_the_right_token_is_refused(token_srv, headers, params, status, named):
    with token_srv.client(headers=headers) as http:
        for method, path, body in (
            ("post", "api/command", {"vx": 0.1}),
            ("put", "api/mode", {"mode": "in_place"}),
            ("post", "api/estop/release?generation=0", None),
            ("post", "api/reset", None),
            ("put", "api/limits", {"max_linear": 0.1, "max_angular": 0.5}),
        ):
            response = getattr(http, method)(path, params=params, json=body)
            assert response.status_code == status, path
            assert named in response.json()["detail"], path
    state = token_srv.state()
    assert state["mode"] == "symmetric_ackermann" and state["command"]["vx"] == 0.0


def test_the_token_allows_driving_by_header_or_query(token_srv):
    with token_srv.client(headers=BEARER) as http:
        assert http.post("api/command", json={"vx": 0.1}).status_code == 200
    with token_srv.client() as http:
        assert http.post("api/command", params={"token": TOKEN}, json={"vx": 0.1}).status_code == 200
    token_srv.wait_state(lambda s: s["phase"] == "drive")


def test_reading_and_estop_need_no_token(token_srv):
    with token_srv.client() as http:
        assert http.get("api/state").status_code == 200
        assert http.get("api/info").json()["token_required"] is True
        assert http.post("api/solve", json={"mode": "in_place", "wz": 0.3}).status_code == 200
        assert http.post("api/estop").json()["estop"] is True
        assert token_srv.release(http).status_code == 401
    with token_srv.client(headers=BEARER) as http:
        assert token_srv.release(http).json()["estop"] is False


def test_websocket_without_token_watches_only(token_srv, teleop_factory):
    viewer = teleop_factory(token_srv)
    assert viewer.hello["can_drive"] is False and viewer.hello["token_required"] is True
    for message in ({"type": "take_control"}, {"type": "drive", "vx": 0.1, "vy": 0.0, "wz": 0.0},
                    {"type": "mode", "mode": "in_place"}, {"type": "estop_release", "generation": 0}, {"type": "arm"}):
        viewer.send(message)
        assert "needs the token" in viewer.wait_error()
    viewer.send({"type": "estop"})
    viewer.wait_state(lambda s: s["estop"])
    assert viewer.errors == []

    wrong = teleop_factory(token_srv, token="wrong-token-123")
    assert wrong.hello["can_drive"] is False
    assert "invalid token" in wrong.wait_error()

    driver = teleop_factory(token_srv, token=TOKEN)
    assert driver.hello["can_drive"] is True
    driver.take_control()
    driver.release_estop()
    driver.wait_state(lambda s: not s["estop"])
    with driver.hold(vx=0.2):
        driver.wait_state(lambda s: s["phase"] == "drive")


def test_the_viewer_needs_the_token_too(token_srv):
    with token_srv.client() as http:
        refused = http.get("viser/")
        assert refused.status_code == 401 and "token" in refused.text
        page = http.get("viser/", params={"token": TOKEN})
        assert page.status_code == 200 and "archimede_token" in page.headers["set-cookie"]
    with pytest.raises(InvalidStatus):
        websockets.sync.client.connect(token_srv.ws_url + "viser", subprotocols=["viser-v1.1.1"], open_timeout=10)
    with websockets.sync.client.connect(
        token_srv.ws_url + "viser", subprotocols=["viser-v1.1.1"], open_timeout=10,
        additional_headers={"Cookie": f"archimede_token={TOKEN}"},
    ) as ws:
        assert isinstance(ws.recv(timeout=10), bytes)


@pytest.mark.parametrize(
    ("headers", "status", "named"),
    [({}, 401, "needs the token"), ({"Authorization": "Bearer wrong-token-123"}, 403, "invalid token")],
)
def test_recording_and_replay_control_need_the_token(token_srv, headers, status, named):
    with token_srv.client(headers=headers) as http:
        for method, path, body in (
            ("post", "api/recordings/start", {"note": "not allowed"}),
            ("post", "api/recordings/stop", None),
            ("post", "api/replay", {"name": "20260101-000000-sim.mcap"}),
            ("post", "api/replay/play", None),
            ("post", "api/replay/seek", {"t": 0.0}),
            ("post", "api/replay/speed", {"speed": 2.0}),
            ("delete", "api/replay", None),
        ):
            kwargs = {} if body is None else {"json": body}
            response = http.request(method.upper(), path, **kwargs)
            assert response.status_code == status, path
            assert named in response.json()["detail"], path
        listing = http.get("api/recordings")
        assert listing.status_code == 200 and listing.json()["status"]["recording"] is False
        assert http.get("api/replay").json()["active"] is False


def test_with_the_token_a_recording_is_made_and_anyone_may_list_download_and_watch_it(token_srv):
    with token_srv.client(headers=BEARER) as http:
        started = http.post("api/recordings/start")
        assert started.status_code == 201, started.text
        name = started.json()["name"]
        end = time.monotonic() + 20.0
        while http.get("api/recordings").json()["status"]["written"] < 10:
            assert time.monotonic() < end, "the recorder wrote no ticks within 20 s"
            time.sleep(POLL_INTERVAL)  # a poll interval inside the deadline loop, not a wait
        assert http.post("api/recordings/stop").json()["complete"] is True
    with token_srv.client() as http:
        assert name in {r["name"] for r in http.get("api/recordings").json()["recordings"]}
        download = http.get(f"api/recordings/{name}")
        assert download.status_code == 200 and download.content[:8] == b"\x89MCAP0\r\n"
    with token_srv.client() as http:
        opened = http.post("api/replay", params={"token": TOKEN}, json={"name": name})
        assert opened.status_code == 200 and opened.json()["recording"] == name
        assert http.get("api/replay").json()["active"] is True  # watching needs no token
        assert http.delete("api/replay").status_code == 401
        assert http.delete("api/replay", headers=BEARER).json()["active"] is False


def test_the_api_docs_are_served_without_the_internet(token_srv):
    with token_srv.client() as http:
        docs = http.get("docs")
        assert docs.status_code == 200 and "text/html" in docs.headers["content-type"]
        # Every asset the page loads is local; nothing points at a CDN.
        assert "/docs/assets/swagger-ui-bundle.js" in docs.text and "/docs/assets/swagger-ui.css" in docs.text
        assert "https://" not in docs.text and "http://" not in docs.text
        script = http.get("docs/assets/swagger-ui-bundle.js")
        assert script.status_code == 200 and "javascript" in script.headers["content-type"]
        assert len(script.content) > 100_000
        assert http.get("docs/assets/swagger-ui.css").status_code == 200
        schema = http.get("openapi.json").json()
        assert {"/api/recordings/start", "/api/recordings/stop", "/api/recordings", "/api/recordings/{name}",
                "/api/replay", "/api/replay/play", "/api/replay/seek", "/api/replay/speed"} <= set(schema["paths"])


def test_ctrl_c_stops_the_server_cleanly(launch):
    server = launch(env={"ARCHIMEDE_TOKEN": TOKEN})  # its own: the module's server stays up
    try:
        assert server.state()["phase"] == "idle"
        assert server.stop() == 0
    finally:
        server.stop()
    with pytest.raises(httpx.HTTPError):
        httpx.get(server.url + "api/health", timeout=2.0)


# -- refused configurations and the other commands -------------------------------------------------


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (("serve", "--host", "0.0.0.0"), "not loopback"),
        (("serve", "--token", "short"), "at least 8 characters"),
        (("serve", "--mode", "warp_drive"), "warp_drive"),
        (("serve", "--port", "70000"), "port"),
        (("serve", "--config", "does-not-exist.toml"), "does not exist"),
        (("serve", "--backend", "rover", "--rover-config", "does-not-exist.toml"), "refusing to start"),
        (("serve", "--soil", "B", "--wheel-set", "low_grousers"), "setup with high_grousers"),
        (("serve", "--terrain", "incline", "--slope", "45"), "slope_deg"),
    ],
)
def test_unsafe_or_invalid_configurations_refuse_to_start(args, named):
    result = run_cli(*args)
    assert result.returncode == 2
    assert "refusing to start" in result.stderr and named in result.stderr


def test_config_file_settings_are_validated(tmp_path):
    config = tmp_path / "archimede.toml"
    config.write_text('host = "0.0.0.0"\n')
    result = run_cli("serve", "--config", str(config))
    assert result.returncode == 2 and "not loopback" in result.stderr
    config.write_text("warp = 9\n")
    result = run_cli("serve", "--config", str(config))
    assert result.returncode == 2 and "warp" in result.stderr


def test_campaign_and_report_hand_over_to_analysis(tmp_path):
    help_text = run_cli("campaign", "--help")
    assert help_text.returncode == 0 and "--ray" in help_text.stdout and "spec" in help_text.stdout
    dry = run_cli("campaign", "slope_sweep", "--dry-run")
    assert dry.returncode == 0, dry.stderr
    runs = [json.loads(line) for line in dry.stdout.splitlines()]
    assert len(runs) > 1 and len({json.dumps(r, sort_keys=True) for r in runs}) == len(runs)
    assert run_cli("campaign").returncode == 2  # no spec
    missing = run_cli("report", "recording", str(tmp_path / "absent.mcap"))
    assert missing.returncode == 2 and "absent.mcap" in missing.stderr
    assert run_cli("report", "--help").returncode == 0


def test_unknown_bench_is_refused():
    result = run_cli("bench", "warp")
    assert result.returncode == 2 and "invalid choice" in result.stderr


def test_serve_drives_the_chosen_terrain_and_soil(launch):
    server = launch("--terrain", "incline", "--slope", "10", "--soil", "B")
    try:
        details = server.state()["backend"]["details"]
        assert details["soil"] == "eac1a" and details["terrain"]["kind"] == "incline"
        assert details["terrain"]["slope_deg"] == pytest.approx(10.0)
        with server.client() as http:
            assert http.get("api/info").json()["geometry"]["wheel_radius_m"] == pytest.approx(0.093)
    finally:
        server.stop()
