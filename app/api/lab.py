"""The gait lab over HTTP: the metrics a map carries, a map of two gait fields, the optimiser.

Both computations run the twin's own model (its profile or variant) in a worker process with
a time limit; the answer says which model it used. Bad axes, objectives or bounds are refused
with a 422 naming the field before any work starts. Both are background jobs: the POST answers
202 at once with the job (``Location: /api/lab/jobs/{id}``); ``GET /api/lab/jobs/{id}`` gives
its progress as n of N with the time left, then its result (or its error, with the status it
would have had); ``DELETE`` cancels it. A job is its owner's (the client that started it):
another client's is 403. A client runs one job at a time (app.jobs: fair slots); a second, or
one when every worker is busy, is 429 with Retry-After.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Request, Response
from pydantic import Field

from app import lab
from app.api.deps import OwnerDep, TwinDep, too_busy
from app.api.errors import unprocessable
from app.api.schemas import COMMON, GaitIn, Strict, responses
from app.jobs import Job, JobError, JobsBusy, JobTimeout
from app.twin import Twin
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
    objective: lab.ObjectiveName
    target: float | None = Field(
        None, ge=-lab.MAX_YAW_RATE, le=lab.MAX_YAW_RATE, description="yaw-rate: the yaw rate to reach, rad/s"
    )
    fix: dict[GaitName, Finite] = Field(default_factory=dict, max_length=10, description="fields pinned, user units")
    within: dict[GaitName, Annotated[list[Finite], Field(min_length=2, max_length=2)]] = Field(
        default_factory=dict, max_length=10, description="fields searched, [lo, hi] in user units"
    )
    base: GaitIn | None = Field(None, description="the gait the rest comes from (default: the robot's)")
    seed: int = Field(0, ge=0, le=2**31 - 1)


def _base(twin: Twin, body: GaitIn | None) -> dict[str, float]:
    gait = twin.gait or Gait()
    extra = {} if body is None else body.model_dump(exclude_none=True)
    try:
        return gait.with_user(**extra).to_degrees()
    except ParameterError as exc:
        raise unprocessable(["base", exc.field.removeprefix("Gait.")], exc.allowed, exc.value) from None


def _model(twin: Twin) -> dict[str, Any]:
    state = twin.model_state()
    return {"variant": state.variant, "profile": state.profile, "flags": state.flags}


MAP_TIMEOUT_S = 600.0  # no request waits for it: long enough for a first map's compile on a slow machine
OPTIMIZE_TIMEOUT_S = 900.0
JobId = Annotated[str, Path(max_length=64, pattern=r"^[a-z]+-[0-9a-f]+$", description="the job's id (its 202 said)")]


def _failure(what: str, timeout_s: float) -> Callable[[Exception], tuple[int, str]]:
    def error(exc: Exception) -> tuple[int, str]:
        if isinstance(exc, JobError):
            return exc.status or 422, str(exc)
        if isinstance(exc, JobTimeout):
            return 503, f"the {what} took longer than {timeout_s:g} s and was stopped: ask for less"
        return 500, f"the {what} failed: {exc}"

    return error


async def _start(
    request: Request,
    response: Response,
    owner: str,
    kind: str,
    target: str,
    *args: Any,
    timeout_s: float,
    total: dict[str, Any],
) -> dict[str, Any]:
    try:
        job = await request.app.state.jobs.background.start(
            owner, kind, target, *args, timeout_s=timeout_s, error=_failure(kind, timeout_s), total=total
        )
    except JobsBusy as exc:
        raise too_busy(exc) from None
    response.headers["Location"] = f"/api/lab/jobs/{job.id}"
    return {"job": job.to_dict()}


def _job(request: Request, job_id: str, owner: str) -> Job:
    job: Job | None = request.app.state.jobs.background.get(job_id)
    if job is None:
        raise HTTPException(
            404,
            detail={
                "msg": f"no job {job_id!r}: it never was, or it ended over "
                f"{request.app.state.jobs.background.keep_s:g} s ago"
            },
        )
    if job.owner != owner:
        raise HTTPException(
            403,
            detail={
                "msg": f"job {job_id!r} is another client's: only the client that "
                "started it (its X-Fintwin-Client and -Secret) may see or cancel it"
            },
        )
    return job


@router.get("/metrics", responses=responses(*COMMON))
async def metrics() -> dict[str, Any]:
    """Every metric a map or an optimisation reports: name, label, unit, meaning; the
    optimiser's objectives (``objective_choices``: name, label, and its target's unit or null)."""
    return {
        "metrics": lab.metric_list(),
        "objectives": list(lab.OBJECTIVES),
        "objective_choices": lab.objective_list(),
        "max_side": lab.MAX_MAP_SIDE,
    }


@router.post("/map", status_code=202, responses=responses(*COMMON, 429))
async def gait_map(body: MapIn, request: Request, response: Response, twin: TwinDep, owner: OwnerDep) -> dict[str, Any]:
    """Start a map over two gait fields (x across, y down; up to 64 x 64) with the twin's model,
    every other field from ``base``: a job (202, ``Location: /api/lab/jobs/{id}``) whose result
    has each metric as rows ``[y][x]``, with ``feasible``, ``why`` (the servo limit a cell
    breaks) and ``steady``. Cells are at the periodic steady state. Progress: gaits swum of all."""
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
    return await _start(
        request,
        response,
        owner,
        "map",
        "app.lab:gait_map",
        body.x.model_dump(),
        body.y.model_dump(),
        base,
        twin.params,
        _model(twin),
        timeout_s=MAP_TIMEOUT_S,
        total={"done": 0, "of": body.x.n * body.y.n, "unit": "gaits", "stage": "starting"},
    )


@router.post("/optimize", status_code=202, responses=responses(*COMMON, 429))
async def optimize(
    body: OptimizeIn, request: Request, response: Response, twin: TwinDep, owner: OwnerDep
) -> dict[str, Any]:
    """Start a search for the best gait for the objective within the servos' limits (scipy's
    differential evolution, one batch per generation; deterministic for a seed): a job (202,
    ``Location: /api/lab/jobs/{id}``) whose result is the gait, beside the current gait and the
    best point of a coarse grid over the same space. The gait is only proposed: send it with
    PUT /api/gait. Progress: generations of at most 40."""
    objective: str = body.objective
    if body.objective in lab.TARGET_UNITS:
        if body.target is None:
            raise unprocessable(
                ["target"], f"{objective} needs the target yaw rate ({lab.TARGET_UNITS[body.objective]})"
            )
        objective = f"{objective}={body.target}"
    elif body.target is not None:
        raise unprocessable(["target"], f"{objective} takes no target", body.target)
    base = _base(twin, body.base)
    within = {k: (v[0], v[1]) for k, v in body.within.items()}
    try:
        lab.search_space(dict(body.fix), within, Gait.from_degrees(**base), twin.params)
    except ParameterError as exc:
        section, _, name = exc.field.partition(".")
        raise unprocessable([section, name] if name else [section], exc.allowed, exc.value) from None
    return await _start(
        request,
        response,
        owner,
        "optimize",
        "app.lab:optimize",
        objective,
        dict(body.fix),
        {k: list(v) for k, v in within.items()},
        base,
        twin.params,
        body.seed,
        _model(twin),
        timeout_s=OPTIMIZE_TIMEOUT_S,
        total={"done": 0, "of": lab.MAX_GENERATIONS, "unit": "generations", "stage": "starting"},
    )


@router.get("/jobs", responses=responses(*COMMON))
async def my_jobs(request: Request, owner: OwnerDep) -> dict[str, Any]:
    """Your gait lab jobs (running, and those that ended in the last minutes), without their results."""
    return {"jobs": [j.to_dict(result=False) for j in request.app.state.jobs.background.of(owner)]}


@router.get("/jobs/{job_id}", responses=responses(*COMMON, 404))
async def get_job(job_id: JobId, request: Request, owner: OwnerDep) -> dict[str, Any]:
    """A job of yours: ``state`` (running, done, failed, cancelled), ``progress`` (``done`` of
    ``of`` in its ``unit``, ``elapsed_s``, ``eta_s``: the time left at the rate so far), and once
    done its ``result`` (what the map or optimiser computed) or its ``error`` (``status``: the
    HTTP status it would have had, ``msg``). Ended jobs are kept for a few minutes."""
    return {"job": _job(request, job_id, owner).to_dict()}


@router.delete("/jobs/{job_id}", responses=responses(*COMMON, 404))
async def cancel_job(job_id: JobId, request: Request, owner: OwnerDep) -> dict[str, Any]:
    """Cancel a job of yours (its worker process is ended; the job says ``cancelled``), or
    forget one that has ended."""
    background = request.app.state.jobs.background
    job = _job(request, job_id, owner)
    if background.cancel(job):
        await background.cancelled(job)
    else:
        background.drop(job)
    return {"job": job.to_dict(result=False)}
