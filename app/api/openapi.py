"""The OpenAPI schema, truthful about errors: one error model (ErrorOut) for every error answer,
and every error status an operation can meet documented on it, including the ones that come
from outside its handler:

- 403 from the Host and Origin guard (app.guard), on every operation;
- 413 from the body limit (app.server.BodyLimit), on every operation;
- 400 for a malformed X-Client-Id, 401 and 403 for a missing or wrong token, on every operation
  whose dependencies read them (app.api.deps; found by their parameters, never listed by hand);
- 400 for a body that is not text FastAPI can decode as JSON (not UTF-8), on every operation
  with a body (a body that decodes but is not JSON is a 422);
- 422 for a request that does not match the schema: FastAPI documents it with its own
  HTTPValidationError, replaced here by ErrorOut, which is what the server sends.

Route-specific statuses (404, 409, ...) are declared on the routes, with ErrorOut.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from fastapi import FastAPI

from app.api.deps import CLIENT_ID_PROBLEM
from app.api.models import ErrorOut
from app.guard import SAFE_METHODS

ERROR_REF = f"#/components/schemas/{ErrorOut.__name__}"
#: FastAPI's own 422 model, which the server never sends (app.server's handler sends ErrorOut).
FASTAPI_VALIDATION_MODELS = ("HTTPValidationError", "ValidationError")
#: Methods the guard lets through whatever their Origin, as OpenAPI spells them.
_SAFE = frozenset(method.lower() for method in SAFE_METHODS)
_METHODS = frozenset({"get", "put", "post", "delete", "options", "head", "patch", "trace"})
#: The answer to a JSON body that cannot be decoded or parsed (app.api.errors.http_error).
BODY_UNREADABLE = "The body cannot be read as JSON text (it is not UTF-8, or nests too deeply); detail says which"


def install(app: FastAPI, *, max_body: int, any_origin: Iterable[tuple[str, str]] = ()) -> None:
    """Make `app.openapi()` return the schema with its errors documented (see the module doc).
    `max_body` is the body limit [bytes]; `any_origin` the (method, path) pairs the guard lets
    through from any Origin."""
    generate: Callable[[], dict] = app.openapi
    exempt = frozenset((method.lower(), path) for method, path in any_origin)

    def openapi() -> dict:
        if app.openapi_schema is None:
            document_errors(generate(), max_body=max_body, any_origin=exempt)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def document_errors(schema: dict, *, max_body: int, any_origin: frozenset[tuple[str, str]] = frozenset()) -> dict:
    """Edit `schema` (an OpenAPI document from FastAPI) in place and return it."""
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    error_schema = ErrorOut.model_json_schema(ref_template="#/components/schemas/{model}", mode="serialization")
    for name, definition in error_schema.pop("$defs", {}).items():
        components.setdefault(name, definition)
    components.setdefault(ErrorOut.__name__, error_schema)
    for path, item in schema.get("paths", {}).items():
        for method, operation in item.items():
            if method in _METHODS:
                _document_operation(operation, path, method, max_body, any_origin)
    for name in FASTAPI_VALIDATION_MODELS:
        components.pop(name, None)
    return schema


def _document_operation(operation: dict, path: str, method: str, max_body: int, any_origin) -> None:
    responses = operation.setdefault("responses", {})
    parameters = {(p["in"], p["name"].lower()) for p in operation.get("parameters", [])}
    for response in responses.values():
        schema = response.get("content", {}).get("application/json", {}).get("schema", {})
        if schema.get("$ref", "").rsplit("/", 1)[-1] in FASTAPI_VALIDATION_MODELS:
            response["description"] = (
                "The request does not match the schema (detail lists the fields), or its values "
                "cannot be applied (detail says why)"
            )
            response["content"]["application/json"]["schema"] = {"$ref": ERROR_REF}
    if "requestBody" in operation:
        _add(responses, 400, BODY_UNREADABLE)
    if ("header", "x-client-id") in parameters:
        _add(responses, 400, CLIENT_ID_PROBLEM)
    if ("query", "token") in parameters:
        _add(responses, 401, "The server has a token and the request sends none")
        _add(responses, 403, "The token is wrong")
    if method in _SAFE or (method, path) in any_origin:
        _add(responses, 403, "The Host header does not name this server (app.guard)")
    else:
        _add(
            responses,
            403,
            "The Host header does not name this server, or a web page's Origin is not allowed (app.guard)",
        )
    _add(responses, 413, f"The request body is larger than {max_body} bytes")


def _add(responses: dict, status: int, description: str) -> None:
    """Document `status` with ErrorOut; a status already documented keeps its text, extended."""
    response = responses.get(str(status))
    if response is None:
        responses[str(status)] = {
            "description": description,
            "content": {"application/json": {"schema": {"$ref": ERROR_REF}}},
        }
        return
    existing = response.get("description", "")
    if description not in existing:
        response["description"] = f"{existing}; or: {description}" if existing else description
    response.setdefault("content", {}).setdefault("application/json", {})["schema"] = {"$ref": ERROR_REF}
