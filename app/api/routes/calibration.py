"""Soil calibration from the page: fit the simulated soil to recordings, watch the fit, read its
report, and restart the simulation on the fitted soil.

POST /api/calibrations starts one (app.calibration_jobs: in a spawned worker process, never in
the server's threads, one at a time); GET /api/calibrations/{calibration_id} is its state and
progress, then its report (experiments.calibration: each parameter with its uncertainty, the
gap per run before and after), the fitted soil (as the soil file's fields and as the file's
text) and the plot (a PNG data URL). PUT /api/sim/soil restarts the simulation on a soil given
by its values (the fitted one, for the page's button): through the control loop's reset (lease
and e-stop rules as for POST /api/reset), and only when the backend is the simulation.

Starting a calibration and changing the soil need the token when one is set (a calibration
takes a core for a while; a new soil resets the rover); reading needs nothing, like the
recordings' analyses. A calibration is accepted before its recordings are read: one that is
missing, or without slope, truth or motion, fails it, and its status says which and why. The
handlers are plain defs: FastAPI runs them in its thread pool, so reading the small progress
and report files and starting the worker process never block the event loop.
"""

from __future__ import annotations

import base64
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Path, status
from pydantic import Field

from app.api.deps import Driver, RuntimeDep, port_errors
from app.api.models import RECORDING_NAME_PATTERN, ErrorOut, _In, _Out
from app.calibration_jobs import CalibrationBusy, CalibrationRefused, Job
from experiments.calibration_report import PLOT_FILE, SOIL_FILE
from sim.soil_file import NAME_PATTERN, SoilFileError, soil_from_mapping
from sim.soils import GROUNDS, SETUPS, SOIL_PARAMETERS, SOILS

router = APIRouter(prefix="/api/calibrations", tags=["calibration"])
soil_router = APIRouter(prefix="/api/sim", tags=["calibration"])

#: The soils a calibration may start from: the ones with a slip model, and the setups on them.
StartSoil = Literal[tuple(g for g in GROUNDS if g in SETUPS or SOILS[g].deformable)]  # type: ignore[valid-type]
#: The parameters a fit may name (experiments.calibration.FITTABLE; test_calibration_api checks they agree).
FitName = Literal["cohesion", "friction_angle", "shear_modulus", "sinkage", "rolling_resistance", "contact_friction"]
ID_PATTERN = r"^[0-9a-f]{8}$"
CalibrationId = Annotated[
    str, Path(description="A calibration's id, as POST /api/calibrations answered it", examples=["0a1b2c3d"],
              json_schema_extra={"pattern": ID_PATTERN})
]
#: Where a started calibration's id leads (OpenAPI links, for clients and schemathesis' stateful runs).
LINKS = {"GetCalibration": {"operationRef": "#/paths/~1api~1calibrations~1{calibration_id}/get",
                            "parameters": {"calibration_id": "$response.body#/id"}}}


class CalibrationStartIn(_In):
    recordings: list[Annotated[str, Field(max_length=200, json_schema_extra={"pattern": RECORDING_NAME_PATTERN})]] = Field(
        min_length=1, max_length=20, description="Recording file names, as GET /api/recordings lists them"
    )
    start: StartSoil = Field(description="The soil the fit starts from (and keeps the other parameters of)")
    fit: list[FitName] = Field(min_length=1, max_length=6, description="The soil parameters to fit")
    slope_deg: float | None = Field(
        None, ge=0.0, le=30.0, description="Slope [deg] of the recordings whose metadata does not say it"
    )


class SoilSourcesIn(_In):
    """Where each value comes from (free text), as in a soil file's [sources] table."""

    contact_friction: str | None = Field(None, max_length=500)
    cohesion: str | None = Field(None, max_length=500)
    friction_angle: str | None = Field(None, max_length=500)
    shear_modulus: str | None = Field(None, max_length=500)
    sinkage: str | None = Field(None, max_length=500)
    rolling_resistance: str | None = Field(None, max_length=500)
    strength_cv: str | None = Field(None, max_length=500)
    variability_length: str | None = Field(None, max_length=500)


def _soil_number(name: str, description: str) -> Any:
    """A soil parameter's field, bounded by sim.soils.SOIL_PARAMETERS (the one home of the bounds
    Soil itself checks): a value out of them is a 422 naming the field."""
    parameter = SOIL_PARAMETERS[name]
    return Field(**parameter.schema(), description=f"{description} [{parameter.unit}]")


class SoilIn(_In):
    """A deformable soil, the fields of a soil file (sim.soil_file) in SI units: what a
    calibration's report gives as `fitted`. The bounds are the soil model's (sim.soils.
    SOIL_PARAMETERS): the span in which the simulator's slip model stays finite."""

    name: str = Field(max_length=64, json_schema_extra={"pattern": NAME_PATTERN.pattern}, description="The soil's name")
    label: str = Field(max_length=200, description="Free text")
    deformable: Literal[True] = Field(description="The slip model applies (rigid ground is chosen with --soil hard)")
    contact_friction: float = _soil_number("contact_friction", "Coulomb friction of the wheel contact")
    cohesion: float = _soil_number("cohesion", "c")
    friction_angle: float = _soil_number("friction_angle", "phi")
    shear_modulus: float = _soil_number("shear_modulus", "Janosi-Hanamoto K")
    sinkage: float = _soil_number("sinkage", "static sinkage z")
    rolling_resistance: float = _soil_number("rolling_resistance", "f_rr")
    strength_cv: float = _soil_number("strength_cv", "strength variation over the ground")
    variability_length: float = _soil_number("variability_length", "its correlation length")
    sources: SoilSourcesIn = Field(default_factory=SoilSourcesIn)


class CalibrationOut(_Out):
    """A calibration: running (progress), done (its report, fitted soil and plot) or failed (why)."""

    id: str = Field(description="Its id, for GET /api/calibrations/{calibration_id}", json_schema_extra={"pattern": ID_PATTERN})
    state: Literal["running", "done", "failed"]
    progress: float = Field(ge=0.0, le=1.0, description="Fraction of the fit's budget of candidate soils used")
    runs_simulated: int = Field(description="Recording replays simulated so far")
    evaluations: int = Field(description="Candidate soils replayed so far")
    max_evaluations: int = Field(description="The fit's budget of candidate soils (0 before the first replay)")
    message: str = Field(description="What is happening, what was fitted, or why it failed")
    recordings: list[str]
    start: str
    fit: list[str]
    slope_deg: float | None
    report: dict[str, Any] | None = Field(
        description="calibration.json once done: each parameter's start, fitted value and uncertainty "
        "(standard deviation, soil file units), their correlation, the gap per run before and after, "
        "and `fitted`, the fitted soil's values (PUT /api/sim/soil takes them)"
    )
    fitted_soil_toml: str | None = Field(description="The fitted soil file (for --soil-file), once done")
    plot_png: str | None = Field(description="Slip against slope (recorded, before, after) as a PNG data URL, once done")
    can_apply: bool = Field(description="Done, and the backend is the simulation: PUT /api/sim/soil can restart it on the fit")


class SoilAppliedOut(_Out):
    accepted: bool
    soil: str = Field(description="The soil the simulation restarts on")


def _out(runtime, job: Job) -> CalibrationOut:
    facts = job.status()
    files = facts.pop("files")
    toml = plot = None
    if SOIL_FILE in files:
        toml = (job.directory / SOIL_FILE).read_text()
        plot = "data:image/png;base64," + base64.b64encode((job.directory / PLOT_FILE).read_bytes()).decode()
    return CalibrationOut(**facts, fitted_soil_toml=toml, plot_png=plot,
                          can_apply=facts["state"] == "done" and runtime.simulated)


@router.post(
    "", status_code=202, response_model=CalibrationOut,
    responses={202: {"description": "Accepted: the calibration runs; poll its status", "links": LINKS},
               400: {"model": ErrorOut, "description": "A name that is not a recording file name"},
               409: {"model": ErrorOut, "description": "A calibration is running, or a recording is still being written"}},
    summary="Start fitting the simulated soil to recordings (in a worker process; poll GET .../{calibration_id})",
)
def start_calibration(runtime: RuntimeDep, body: CalibrationStartIn, _driver: Driver) -> CalibrationOut:
    paths = []
    for name in body.recordings:
        try:
            paths.append(runtime.recorder.path_for(name))
        except ValueError as error:
            raise HTTPException(status.HTTP_400_BAD_REQUEST, str(error)) from None
        except FileNotFoundError:  # the calibration fails on it, naming it
            paths.append(runtime.recorder.directory / name)
    recorder = runtime.recorder.status()
    if recorder["recording"] and recorder["name"] in body.recordings:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"recording {recorder['name']!r} is still being written; POST /api/recordings/stop first")
    try:
        job = runtime.calibrations.start(paths, body.start, list(body.fit), body.slope_deg)
    except CalibrationBusy as error:
        raise HTTPException(status.HTTP_409_CONFLICT, str(error)) from None
    except CalibrationRefused as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
    return _out(runtime, job)


@router.get(
    "/{calibration_id}", response_model=CalibrationOut,
    responses={404: {"model": ErrorOut, "description": "No calibration with this id (the server forgets them at restart)"}},
    summary="A calibration's state and progress; its report, fitted soil and plot once done",
)
def get_calibration(runtime: RuntimeDep, calibration_id: CalibrationId) -> CalibrationOut:
    job = runtime.calibrations.get(calibration_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no calibration {calibration_id!r}; GET /api/calibrations lists them")
    return _out(runtime, job)


@soil_router.put(
    "/soil", status_code=202, response_model=SoilAppliedOut,
    responses={409: {"model": ErrorOut, "description": "Not the simulation, another client holds the lease, or the "
                                                        "e-stop is latched"}},
    summary="Restart the simulation on this soil (a reset: the rover back at its start, stopped)",
)
def set_soil(runtime: RuntimeDep, body: SoilIn, driver: Driver) -> SoilAppliedOut:
    """The soil's values as a soil file holds them (a calibration's report.fitted); the wheel set
    stays. The simulation takes it with the reset, which the lease and e-stop rules allow or refuse."""
    if not runtime.simulated:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"the backend is {runtime.settings.rover.backend!r}: only the simulation's soil can be changed")
    values = body.model_dump()
    values["sources"] = {k: v for k, v in values["sources"].items() if v is not None}
    try:
        soil = soil_from_mapping(values, "PUT /api/sim/soil")
    except SoilFileError as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
    with port_errors():
        runtime.restart_on_soil(soil, source=driver)
    return SoilAppliedOut(accepted=True, soil=soil.name)
