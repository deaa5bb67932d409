"""The e-stop: any client may latch it (no token, no lease); releasing it needs both, and names
the press it releases (?generation=, required: 422 without it)."""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import APIRouter, Query

from app.api.deps import Control, Driver, Source, port_errors
from app.api.models import EStopOut
from app.api.routes.drive import REFUSALS

router = APIRouter(prefix="/api/estop", tags=["estop"])


def _out(control) -> EStopOut:
    state = control.snapshot()
    return EStopOut(
        estop=control.estop_latched, generation=control.estop_generation, phase=state.phase.value, message=state.message
    )


@router.post("", response_model=EStopOut, summary="Latch the e-stop: wheels stop now")
async def estop(control: Control, source: Source) -> EStopOut:
    control.estop(source)
    return _out(control)


@router.post("/release", response_model=EStopOut, responses=REFUSALS, summary="Unlatch the e-stop")
async def release(
    control: Control,
    driver: Driver,
    generation: Annotated[int, Query(
        ge=0,
        description="Required: the estop_generation the operator saw. A release clears that press and "
        "the ones before it, never a later one (409): a press nobody has seen stays latched",
    )],
) -> EStopOut:
    with port_errors():
        # It waits for the control loop to apply it: off the event loop.
        await asyncio.to_thread(control.release_estop, driver, generation)
    return _out(control)
