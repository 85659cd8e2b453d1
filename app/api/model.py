"""The model the prediction uses: variant and parameters."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.api.deps import Authorized, client_id, get_twin
from app.api.errors import http_error
from app.api.schemas import ModelIn
from app.control import ControlHeld
from app.twin import Twin
from model import FishParams, ParameterError

router = APIRouter(prefix="/api", tags=["model"], dependencies=[Authorized])


@router.get("/model")
def get_model(twin: Twin = Depends(get_twin)) -> dict:
    """The variant, its flags and every parameter of the prediction (SI units in the names)."""
    return twin.model_info()


@router.put("/model")
def put_model(body: ModelIn, twin: Twin = Depends(get_twin), client: str | None = Depends(client_id)) -> dict:
    """Change the prediction's variant and parameters; the live stepper keeps its state."""
    try:
        twin.set_params(FishParams.variant_with(body.variant, body.params), client)
    except (ParameterError, ControlHeld) as exc:
        raise http_error(exc) from None
    return twin.model_info()
