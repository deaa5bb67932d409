"""The token rule every driving WebSocket (teleop and Foxglove) applies on its handshake."""

from __future__ import annotations

import pytest
from starlette.requests import HTTPConnection

from app.api.driving_client import admit
from app.settings import Settings

TOKEN = "a-long-enough-token-for-tests"


def handshake(headers: dict[str, str] | None = None, query: str = "") -> HTTPConnection:
    raw = [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    return HTTPConnection(
        {
            "type": "websocket",
            "path": "/",
            "headers": raw,
            "query_string": query.encode(),
        }
    )


def with_token() -> Settings:
    return Settings.model_validate({"server": {"token": TOKEN}})


@pytest.mark.parametrize(
    "connection",
    [
        handshake({"Authorization": f"Bearer {TOKEN}"}),
        handshake(query=f"token={TOKEN}"),
    ],
    ids=["bearer", "query"],
)
def test_the_token_by_header_or_query_may_drive(connection):
    admission = admit(with_token(), connection)
    assert admission.can_drive and admission.notice is None


def test_no_token_watches_silently_and_a_wrong_one_is_told():
    silent = admit(with_token(), handshake())
    assert not silent.can_drive and silent.notice is None
    wrong = admit(with_token(), handshake(query="token=not-the-token-at-all"))
    assert (
        not wrong.can_drive and wrong.notice == "invalid token: connected to watch only"
    )


def test_without_a_token_set_everyone_may_drive():
    assert admit(Settings(), handshake()).can_drive
