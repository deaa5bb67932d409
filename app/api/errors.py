"""Error answers that render whatever the request held: no body gives a 500.

A request's own text is echoed in its error (pydantic's `input`, a refusal's detail naming the
value), and some of it cannot be encoded as UTF-8: a lone surrogate, which a JSON escape such as
"\\ud800" decodes to (pydantic refuses one in a str field: 422 string_unicode), and bytes that
are not UTF-8. Those are replaced (U+FFFD) in what is echoed; should an echo still not render,
it is left out. A JSON body that cannot be decoded or parsed at all (not UTF-8, nested past the
parser's limit) is a 400 that says which.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import Request
from fastapi.encoders import jsonable_encoder
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException

from backend.jsonable import plain

#: A UTF-16 surrogate code point: in a str only when alone (JSON "\ud800"), never encodable.
_SURROGATE = re.compile("[\ud800-\udfff]")
#: What an unencodable character or byte is echoed as.
REPLACEMENT = "\ufffd"


def echoable(value: Any) -> Any:
    """`value` with every str and bytes inside made encodable as UTF-8 (replaced characters)."""
    if isinstance(value, str):
        return _SURROGATE.sub(REPLACEMENT, value)
    if isinstance(value, (bytes, bytearray)):
        return bytes(value).decode("utf-8", errors="replace")
    if isinstance(value, dict):
        return {echoable(key): echoable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [echoable(item) for item in value]
    return value


def body_not_text(error: UnicodeDecodeError) -> str:
    """The 400's detail for a JSON body that cannot be decoded."""
    return (
        f"the body is not UTF-8 text: byte 0x{error.object[error.start]:02x} at position {error.start} "
        f"cannot be decoded ({error.encoding}: {error.reason}); send JSON encoded as UTF-8"
    )


#: What a validation error keeps when its echo cannot be rendered.
_UNECHOED = ("type", "loc", "msg")


async def validation_error(request: Request, error: RequestValidationError) -> JSONResponse:
    """422 listing the fields, the refused input echoed: encodable (echoable()), and NaN or
    Infinity as null (plain()), where FastAPI's own handler would fail to render either."""
    errors = error.errors()
    try:
        return JSONResponse(status_code=422, content={"detail": plain(jsonable_encoder(echoable(errors)))})
    except (TypeError, ValueError):  # an input of some other kind: the fields without the echo
        detail = [{key: item[key] for key in _UNECHOED if key in item} for item in errors]
        return JSONResponse(status_code=422, content={"detail": plain(echoable(detail))})


async def http_error(request: Request, error: HTTPException) -> Response:
    """FastAPI's HTTPException answer, with a detail that can be rendered; its 400 for a body
    it could not decode says why (the byte, or the nesting) instead of "There was an error
    parsing the body"."""
    cause = error.__cause__
    if isinstance(cause, UnicodeDecodeError):
        error = HTTPException(400, body_not_text(cause))
    elif isinstance(cause, RecursionError):  # the JSON parser's nesting limit
        error = HTTPException(400, "the body's JSON nests too deeply to be parsed; no API body nests more than a few levels")
    else:
        error = HTTPException(error.status_code, echoable(error.detail), headers=error.headers)
    return await http_exception_handler(request, error)
