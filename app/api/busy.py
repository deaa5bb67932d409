"""The refusals of an expensive request (app.limits) as the OpenAPI lists them: answered at once,
with Retry-After."""

from app.api.models import ErrorOut

BUSY = {
    429: {"model": ErrorOut, "description": "This client has a preview, regions or analysis request in flight"},
    503: {"model": ErrorOut, "description": "The server computes as many of them as it allows"},
}
