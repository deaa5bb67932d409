"""Schemathesis hooks for test_openapi_contract (loaded by the CLI from SCHEMATHESIS_HOOKS).

One rule of the API cannot be written in JSON Schema: |(vx, vy)| <= API_MAX_LINEAR_SPEED on
POST /api/command and POST /api/solve (in the body) and GET /api/preview (in the query) is a disc, and the schema can only bound vx and vy each
on its own (the disc's bounding square). The models' descriptions state the rule (DISC_RULE). A
schema-valid pair outside the disc is refused with the documented 422, which schemathesis'
positive_data_acceptance check (ST202) would report. Only that failure is dropped, and only when
the request really was outside the disc and the answer was that 422: any other rejection of
valid data on these operations (an unknown mode, a wrong bound) still fails the run.

A second rule of the same kind: each steering range [low, high] of POST /api/regions and POST
/api/geometry needs low < high and a span under 180 deg, a relation between two numbers the
schema can only bound each on its own (GeometryIn's description states it). The same failure is
dropped there, and only when the request's ranges break that documented relation, checked here
from its statement (not by the server's own check, which would excuse any refusal it makes).
"""

from __future__ import annotations

import math

import schemathesis

from control.config import API_MAX_LINEAR_SPEED

#: The operations whose body carries vx and vy under the disc rule.
DISC_OPERATIONS = frozenset({("POST", "/api/command"), ("POST", "/api/solve"), ("GET", "/api/preview")})
#: The operations whose body carries steering ranges under the range rule.
RANGE_OPERATIONS = frozenset({("POST", "/api/regions"), ("POST", "/api/geometry")})
#: Code of schemathesis' "schema-valid request rejected" failure.
POSITIVE_DATA_REJECTED = "ST202"


def outside_disc(body: object) -> bool:
    """The body (or query) is a JSON object whose vx and vy are numbers with |(vx, vy)| over the bound."""
    if not isinstance(body, dict):
        return False
    vx, vy = body.get("vx", 0.0), body.get("vy", 0.0)
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (vx, vy))
    return numbers and math.hypot(vx, vy) > API_MAX_LINEAR_SPEED


def ranges_break_the_relation(body: object) -> bool:
    """The body is a JSON object whose steer_limits_deg holds four [low, high] pairs of numbers
    of which one has low >= high or spans 180 deg or more."""
    if not isinstance(body, dict):
        return False
    pairs = body.get("steer_limits_deg")
    if not (isinstance(pairs, list) and len(pairs) == 4):
        return False
    broken = False
    for pair in pairs:
        if not (isinstance(pair, list) and len(pair) == 2):
            return False
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pair):
            return False
        low, high = pair
        broken = broken or low >= high or high - low >= 180.0
    return broken


@schemathesis.hook
def filter_failure(context, failure, case, response) -> bool:
    """False (drop) for the disc rule's and the range rule's 422 on schema-valid data; True
    (keep) for all else."""
    if getattr(failure, "code", None) != POSITIVE_DATA_REJECTED or response.status_code != 422:
        return True
    operation = (case.method.upper(), case.operation.path)
    disc_refusal = operation in DISC_OPERATIONS and (outside_disc(case.body) or outside_disc(case.query))
    range_refusal = operation in RANGE_OPERATIONS and ranges_break_the_relation(case.body)
    return not (disc_refusal or range_refusal)
