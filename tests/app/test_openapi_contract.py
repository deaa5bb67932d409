"""The OpenAPI schema is a contract the live server keeps: schemathesis (its CLI, every check)
against a real `archimede serve` process, and the parts of the schema it relies on checked one
by one (one error model, the closed sets, the patterns of what the server checks by hand).

The schemathesis run: examples, coverage, fuzzing and stateful phases, with `--checks all`,
`--max-examples MAX_EXAMPLES` and the fixed SEED, so a failure is reproducible (its report gives
a curl line for each failing request). The coverage phase is deterministic and does most of the
work (boundary values, each constraint broken in turn, missing headers, every undeclared method
and its Allow header); fuzzing adds random requests, and stateful chains of them along the links
schemathesis infers (a recording started, then fetched by the name it answered). No operation is
excluded: the server runs the simulation, and its recordings go to a temporary directory. The
one rule JSON Schema cannot state (the |(vx, vy)| disc) is exempted in schemathesis_hooks.py,
where the reason is written. About 15-20 s on two shared cores, plus the server's start.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.api.deps import CLIENT_ID
from app.api.models import RECORDING_NAME_PATTERN
from app.server import MAX_BODY, create_app
from app.settings import Settings
from kinematics import DRIVE_MODES, POLICIES
from recording import recording_path

HOOKS = Path(__file__).with_name("schemathesis_hooks.py")
#: The generation seed; a failure names it, and re-running with it repeats the same requests.
SEED = 20260101
#: Test cases per operation in the fuzzing and stateful phases (coverage is not bounded by it).
MAX_EXAMPLES = 10
PHASES = "examples,coverage,fuzzing,stateful"
#: Bound on the whole schemathesis run [s]: it takes 15-40 s on 2 quiet cores, and was seen
#: over 80 s on a slow machine's busy ones (the first analysis request spawns a worker at
#: niceness +10). Only a hung run should meet it.
RUN_TIMEOUT = 600.0
ERROR_REF = "#/components/schemas/ErrorOut"


@pytest.fixture(scope="module")
def contract_server(launch, tmp_path_factory):
    """A server of its own: schemathesis leaves it e-stopped, with odd limits and recordings."""
    server = launch("--recordings", str(tmp_path_factory.mktemp("recordings")))
    yield server
    server.stop()


@pytest.fixture(scope="module")
def schema() -> dict:
    return create_app(Settings(), port=8000).openapi()


def _operations(schema: dict):
    for path, item in schema["paths"].items():
        for method, operation in item.items():
            yield method.upper(), path, operation


# -- the schema -----------------------------------------------------------------------------------


def test_every_error_answer_is_documented_with_the_one_error_model(schema):
    assert "HTTPValidationError" not in schema["components"]["schemas"]
    for method, path, operation in _operations(schema):
        responses = operation["responses"]
        assert {"403", "413"} <= set(responses), (method, path)  # the Host/Origin guard, the body limit
        assert str(MAX_BODY) in responses["413"]["description"]
        for status, response in responses.items():
            if int(status) >= 400:
                assert response["content"]["application/json"]["schema"] == {"$ref": ERROR_REF}, (method, path)
        names = {p["name"].lower() for p in operation.get("parameters", [])}
        if "x-client-id" in names:
            assert "400" in responses, (method, path)
        if "token" in names:
            assert {"401", "403"} <= set(responses), (method, path)
        if "requestBody" in operation:
            assert {"400", "422"} <= set(responses), (method, path)


def _enums(field: dict) -> list:
    return [field.get("enum")] + [branch.get("enum") for branch in field.get("anyOf", [])]


def test_modes_and_policies_are_enums_of_what_the_server_knows(schema):
    schemas = schema["components"]["schemas"]
    for model in ("ModeIn", "SolveIn", "ModeOut", "SolveOut", "RegionsOut", "RoverStateOut", "DriveModeOut"):
        properties = schemas[model]["properties"]
        assert list(DRIVE_MODES) in _enums(properties.get("mode") or properties["name"]), model
        if "policy" in properties:
            assert list(POLICIES) in _enums(properties["policy"]), model
    regions = next(p for p in schema["paths"]["/api/regions"]["get"]["parameters"] if p["name"] == "mode")
    assert list(DRIVE_MODES) in _enums(regions["schema"])


def test_the_client_id_and_recording_name_patterns_are_in_the_schema(schema):
    command = schema["paths"]["/api/command"]["post"]["parameters"]
    client_id = next(p for p in command if p["name"].lower() == "x-client-id")
    assert client_id["schema"]["pattern"] == CLIENT_ID.pattern
    download = schema["paths"]["/api/recordings/{name}"]["get"]["parameters"]
    assert download[0]["schema"]["pattern"] == RECORDING_NAME_PATTERN
    assert schema["components"]["schemas"]["ReplayOpenIn"]["properties"]["name"]["pattern"] == RECORDING_NAME_PATTERN


@given(
    st.one_of(
        st.from_regex(RECORDING_NAME_PATTERN),
        st.text(alphabet="a0._-/\\\n", max_size=12).map(lambda stem: stem + ".mcap"),
        st.text(max_size=20),
    )
)
def test_the_schema_pattern_of_recording_names_is_the_servers_rule(name):
    try:
        recording_path(Path("/nonexistent-recordings"), name)
    except ValueError:
        accepted = False
    except FileNotFoundError:
        accepted = True
    assert accepted == bool(re.search(RECORDING_NAME_PATTERN, name)), name


# -- the server's answers the schema promises -----------------------------------------------------

UNDECLARED_METHODS = [
    ("options", "api/mode", "GET, PUT"),
    ("delete", "api/estop", "POST"),
    ("get", "api/recordings/start", "POST"),  # an action, not a recording named "start"
    ("put", "api/recordings/20260101-120000-sim.mcap", "GET"),
]


@pytest.mark.parametrize(("method", "path", "allow"), UNDECLARED_METHODS)
def test_an_undeclared_method_is_a_405_that_lists_the_methods_of_the_path(contract_server, method, path, allow):
    with contract_server.client() as http:
        response = http.request(method.upper(), path)
    assert response.status_code == 405
    assert response.headers["allow"] == allow
    assert response.json() == {"detail": f"{method.upper()} is not allowed here; allowed: {allow}"}


def test_a_body_that_is_not_utf8_is_a_documented_400(contract_server):
    with contract_server.client() as http:
        response = http.post("api/solve", content=b"\xff\xfe{", headers={"content-type": "application/json"})
    assert response.status_code == 400
    assert response.json()["detail"].startswith("the body is not UTF-8 text: byte ")


def test_an_unknown_mode_is_a_422_listing_the_field(contract_server):
    with contract_server.client() as http:
        response = http.post("api/solve", json={"mode": "warp_drive"})
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body", "mode"] and error["input"] == "warp_drive"
    assert all(f"'{mode}'" in error["msg"] for mode in DRIVE_MODES)


# -- schemathesis ---------------------------------------------------------------------------------


def test_the_live_server_keeps_its_openapi_contract(contract_server, tmp_path):
    command = [
        sys.executable, "-m", "schemathesis.cli", "run", contract_server.url + "openapi.json",
        "--checks", "all",
        "--phases", PHASES,
        "--max-examples", str(MAX_EXAMPLES),
        "--seed", str(SEED),
        "--workers", "1",
        "--generation-database", "none",  # nothing written to the tree, nothing carried between runs
        "--request-timeout", "120",
        # Speed is the benches' to measure, not this contract's: schemathesis' own response-time
        # check (10 s by default under --checks all) failed on a report made on a busy machine.
        "--max-response-time", "120",
        "--no-color",
    ]  # fmt: skip
    env = {**os.environ, "SCHEMATHESIS_HOOKS": str(HOOKS)}
    try:
        # In a temporary directory: schemathesis keeps its crash cache in ./.schemathesis.
        run = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT)
    except subprocess.TimeoutExpired as timeout:
        pytest.fail(f"schemathesis ran over {RUN_TIMEOUT} s; its output so far:\n{timeout.stdout}")
    report = run.stdout + run.stderr
    assert run.returncode == 0, f"schemathesis found failures (seed {SEED}):\n{report}"
    assert "No issues found" in report, report
    tested = re.search(r"Tested: (\d+)", report)
    operations = sum(1 for _ in _operations(create_app(Settings(), port=8000).openapi()))
    assert tested is not None and int(tested.group(1)) == operations, report
