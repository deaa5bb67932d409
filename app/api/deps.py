"""FastAPI dependencies, as Annotated aliases: the control loop, the settings, who is calling,
and the token check that guards driving."""

from __future__ import annotations

import contextlib
import re
import secrets
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Query, Request, status

from app.runtime import Runtime
from app.settings import Settings
from backend.interface import ArmRefused
from control import ControlLoop, EStopLatched, UnknownEStop, UnreachableMode
from control.lease import LeaseError

#: An X-Client-Id header names a REST client in the lease (letters, digits, ._:- only).
CLIENT_ID = re.compile(r"^[A-Za-z0-9._:-]{1,64}$")
#: The refusal of a bad X-Client-Id (400).
CLIENT_ID_PROBLEM = "X-Client-Id must be 1-64 characters from letters, digits and . _ : -"


def get_runtime(request: Request) -> Runtime:
    return request.app.state.runtime


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_control(request: Request) -> ControlLoop:
    return request.app.state.runtime.control


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
Control = Annotated[ControlLoop, Depends(get_control)]


def client_source(
    request: Request,
    x_client_id: Annotated[
        str | None,
        Header(
            description="Names this REST client in the control lease (400 when it does not match the pattern)",
            json_schema_extra={"pattern": CLIENT_ID.pattern},
        ),
    ] = None,
) -> str:
    """The lease name of a REST caller: rest:<X-Client-Id> or rest:<client address>. The
    header's pattern is in the schema, but checked here so the refusal is a 400 that says what
    the header must be."""
    if x_client_id is not None:
        if not CLIENT_ID.match(x_client_id):
            raise HTTPException(status.HTTP_400_BAD_REQUEST, CLIENT_ID_PROBLEM)
        return f"rest:{x_client_id}"
    host = request.client.host if request.client is not None else "unknown"
    return f"rest:{host}"


def token_problem(settings: Settings, provided: str | None) -> tuple[int, str] | None:
    """None when `provided` may drive; else (HTTP status, message)."""
    expected = settings.server.token_value
    if expected is None:
        return None
    if not provided:
        return (
            status.HTTP_401_UNAUTHORIZED,
            "driving needs the token: send 'Authorization: Bearer <token>' or '?token=<token>'",
        )
    if not secrets.compare_digest(provided.encode(), expected.encode()):
        return status.HTTP_403_FORBIDDEN, "invalid token"
    return None


def bearer(authorization: str | None) -> str | None:
    """The token of an 'Authorization: Bearer <token>' header, else None."""
    if authorization is None:
        return None
    scheme, _, value = authorization.partition(" ")
    return value.strip() if scheme.lower() == "bearer" else None


def require_driver(
    settings: SettingsDep,
    source: Annotated[str, Depends(client_source)],
    authorization: Annotated[str | None, Header(description="Bearer <token>, when a token is set")] = None,
    token: Annotated[str | None, Query(description="The token, for clients that cannot set headers")] = None,
) -> str:
    """The caller's lease name, after the token check (401 missing, 403 wrong)."""
    problem = token_problem(settings, bearer(authorization) or token)
    if problem is not None:
        code, message = problem
        headers = {"WWW-Authenticate": "Bearer"} if code == status.HTTP_401_UNAUTHORIZED else None
        raise HTTPException(code, message, headers=headers)
    return source


Source = Annotated[str, Depends(client_source)]
Driver = Annotated[str, Depends(require_driver)]


@contextlib.contextmanager
def port_errors() -> Iterator[None]:
    """Turn control-loop refusals into HTTP errors: 409 lease, e-stop or the backend refusing
    to arm (its reason as the detail), a release of an e-stop that has not happened, a drive mode
    the rover's steering cannot reach; 422 bad values."""
    try:
        yield
    except (LeaseError, EStopLatched, ArmRefused, UnknownEStop, UnreachableMode) as error:
        raise HTTPException(status.HTTP_409_CONFLICT, str(error)) from None
    except ValueError as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
