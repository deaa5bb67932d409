"""No body gives a 500: lone surrogates (a JSON escape such as "\\ud800"), bytes that are not
UTF-8 and JSON nested past the parser's limit get a 4xx naming the problem, on a real server,
and change nothing."""

from __future__ import annotations

import json

import pytest

#: (method, path, the body field a text value goes into). Each field takes text (a mode, a
#: note, a recording name) or a number; a lone surrogate must be refused either way.
ROUTES = [
    ("PUT", "api/mode", "mode"),
    ("POST", "api/command", "vx"),
    ("PUT", "api/limits", "max_linear"),
    ("POST", "api/solve", "mode"),
    ("POST", "api/recordings/start", "note"),
    ("POST", "api/replay", "name"),
]
ROUTE_IDS = [f"{method} {path}" for method, path, _ in ROUTES]
#: Deeper than Python's JSON parser can go, well inside the body limit (64 KiB).
DEEP = b"[" * 60000


def unchanged(srv) -> None:
    state = srv.state()
    assert state["mode"] == "symmetric_ackermann" and state["command"] == {"vx": 0.0, "vy": 0.0, "wz": 0.0}
    assert srv.client().get("api/recordings").json()["status"]["recording"] is False


@pytest.mark.parametrize(("method", "path", "field"), ROUTES, ids=ROUTE_IDS)
def test_a_lone_surrogate_is_a_422_naming_the_field(srv, method, path, field):
    body = '{"' + field + '": "\\ud800"}'  # the escape itself, as a client would send it
    with srv.client() as http:
        response = http.request(method, path, content=body.encode(), headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    errors = response.json()["detail"]
    (error,) = [e for e in errors if e["loc"] == ["body", field]]
    assert error["input"] == "\ufffd"  # echoed, with the unencodable character replaced
    unchanged(srv)


@pytest.mark.parametrize(("method", "path", "field"), ROUTES, ids=ROUTE_IDS)
def test_a_body_that_is_not_utf8_is_a_400_naming_the_byte(srv, method, path, field):
    body = b'{"%s": "\xff\xfe"}' % field.encode()
    with srv.client() as http:
        response = http.request(method, path, content=body, headers={"content-type": "application/json"})
        plain_text = http.request(method, path, content=body, headers={"content-type": "text/plain"})
    assert response.status_code == 400, response.text
    detail = response.json()["detail"]
    assert "not UTF-8" in detail and f"byte 0xff at position {len(field) + 6}" in detail
    # Not read as JSON: refused as a body that is not an object, its bytes echoed as text.
    assert plain_text.status_code == 422, plain_text.text
    (error,) = plain_text.json()["detail"]
    assert error["loc"] == ["body"] and "\ufffd\ufffd" in error["input"]
    unchanged(srv)


@pytest.mark.parametrize(("method", "path"), [(m, p) for m, p, _ in ROUTES], ids=ROUTE_IDS)
def test_json_nested_past_the_parsers_limit_is_a_400(srv, method, path):
    with srv.client() as http:
        response = http.request(method, path, content=DEEP, headers={"content-type": "application/json"})
    assert response.status_code == 400, response.text
    assert "nests too deeply" in response.json()["detail"]
    unchanged(srv)


def test_a_lone_surrogate_in_a_teleop_frame_is_an_error_frame_and_the_socket_stays(srv, teleop_factory):
    client = teleop_factory(srv)
    client.send('{"type": "mode", "mode": "\\ud800"}')
    assert "malformed JSON" in client.wait_error()
    client.send('{"type": "\\ud800"}')
    assert client.wait_error()
    client.take_control()  # still connected, and it still drives
    client.send(json.dumps({"type": "release_control"}))
    unchanged(srv)
