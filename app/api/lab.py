"""The gait lab over HTTP: the metrics a map carries, a map of two gait fields, the optimiser.

Both computations run the twin's own model (its profile or variant) in a worker process with
a time limit; the answer says which model it used. Bad axes, objectives or bounds are refused
with a 422 naming the field before any work starts.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Request
from pydantic import Field

from app import lab
from app.api.deps import TwinDep
from app.api.errors import unprocessable
from app.api.schemas import COMMON, GaitIn, Strict, responses
from app.jobs import JobError, JobsBusy, JobTimeout
from model import Gait, ParameterError
from model.lab import Axis
from model.params import GAIT_USER_FIELD

router = APIRouter(prefix="/api/lab", tags=["gait lab"])
GaitName = Annotated[str, Field(min_length=1, max_length=40, description="a gait field, e.g. gamma1_deg")]
Finite = Annotated[float, Field(ge=-1e6, le=1e6)]


class AxisIn(Strict):
    field: GaitName
    lo: Finite
    hi: Finite
    n: int = Field(32, ge=2, le=lab.MAX_MAP_SIDE, description="points along the axis")


class MapIn(Strict):
    x: AxisIn
    y: AxisIn
    base: GaitIn | None = Field(None, description="every other field (default: the robot's gait)")


class OptimizeIn(Strict):
    objective: Literal["max-speed", "min-cost-of-transport", "yaw-rate"]
    target: float | None = Field(None, ge=-5.0, le=5.0, description="yaw-rate: the yaw rate to reach, rad/s")
    fix: dict[GaitName, Finite] = Field(default_factory=dict, max_length=10, description="fields pinned, user units")
    within: dict[GaitName, Annotated[list[Finite], Field(min_length=2, max_length=2)]] = Field(
        default_factory=dict, max_length=10, description="fields searched, [lo, hi] in user units")
    base: GaitIn | None = Field(None, description="the gait the rest comes from (default: the robot's)")
    seed: int = Field(0, ge=0, le=2**31 - 1)


def _base(twin, body: GaitIn | None) -> dict[str, float]:
    gait = twin.gait or Gait()
    extra = {} if body is None else body.model_dump(exclude_none=True)
    try:
        return gait.with_user(**extra).to_degrees()
    except ParameterError as exc:
        raise unprocessable(["base", exc.field.removeprefix("Gait.")], exc.allowed, exc.value) from None


def _model(twin) -> dict:
    state = twin.model_state()
    return {"variant": state.variant, "profile": state.profile, "flags": state.flags}


async def _run(request: Request, target: str, *args, timeout_s: float) -> dict:
    try:
        return await request.app.state.jobs.run(target, *args, timeout_s=timeout_s)
    except JobError as exc:
        raise HTTPException(exc.status or 422, detail={"msg": str(exc)}) from None
    except JobTimeout:
        msg = f"the gait lab took longer than {timeout_s:g} s: ask for fewer points"
        raise HTTPException(503, detail={"msg": msg}) from None
    except JobsBusy as exc:
        raise HTTPException(503, detail={"msg": str(exc)}) from None


@router.get("/metrics", responses=responses(*COMMON))
async def metrics() -> dict:
    """Every metric a map or an optimisation reports: name, label, unit, meaning."""
    return {"metrics": lab.metric_list(), "objectives": list(lab.OBJECTIVES), "max_side": lab.MAX_MAP_SIDE}


@router.post("/map", responses=responses(*COMMON, 503))
async def gait_map(body: MapIn, request: Request, twin: TwinDep) -> dict:
    """A map over two gait fields (x across, y down; up to 64 x 64) with the twin's model, every
    other field from ``base``: each metric as rows ``[y][x]``, with ``feasible``, ``why`` (the
    servo limit a cell breaks) and ``steady``. Cells are at the periodic steady state."""
    if body.x.field == body.y.field:
        raise unprocessable(["y", "field"], "must differ from x's field", body.y.field)
    for name, a in (("x", body.x), ("y", body.y)):
        if a.field not in GAIT_USER_FIELD:
            raise unprocessable([name, "field"], f"must be a gait field ({', '.join(GAIT_USER_FIELD)})", a.field)
        try:
            Axis(a.field, a.lo, a.hi, a.n)
        except ParameterError as exc:
            where = exc.field.rsplit(".", 1)[-1]
            raise unprocessable([name, where if where in ("lo", "hi", "n") else "hi"], exc.allowed, exc.value) from None
    base = _base(twin, body.base)
    return await _run(request, "app.lab:gait_map", body.x.model_dump(), body.y.model_dump(), base, twin.params,
                      _model(twin), timeout_s=60.0)


@router.post("/optimize", responses=responses(*COMMON, 503))
async def optimize(body: OptimizeIn, request: Request, twin: TwinDep) -> dict:
    """The best gait for the objective within the servos' limits (scipy's differential
    evolution, one batch per generation; deterministic for a seed), beside the current gait
    and the best point of a coarse grid over the same space. The gait is only proposed: send
    it with PUT /api/gait."""
    objective: str = body.objective
    if objective == "yaw-rate":
        if body.target is None:
            raise unprocessable(["target"], "yaw-rate needs the target yaw rate (rad/s)")
        objective = f"yaw-rate={body.target}"
    elif body.target is not None:
        raise unprocessable(["target"], f"{objective} takes no target", body.target)
    base = _base(twin, body.base)
    within = {k: (v[0], v[1]) for k, v in body.within.items()}
    try:
        lab.search_space(dict(body.fix), within, Gait.from_degrees(**base), twin.params)
    except ParameterError as exc:
        section, _, name = exc.field.partition(".")
        raise unprocessable([section, name] if name else [section], exc.allowed, exc.value) from None
    return await _run(request, "app.lab:optimize", objective, dict(body.fix), {k: list(v) for k, v in within.items()},
                      base, twin.params, body.seed, _model(twin), timeout_s=120.0)
