"""Sessions: record, list, read, export, import video tracks, compare, what-if.

Recording, renaming, deleting and adding a track change shared state and need control;
reading, exporting and comparing do not. Routes that publish or check control run on the
event loop; the store's work goes to threads, a Tracker file's to a worker process.
"""

from __future__ import annotations

import asyncio
import re
import time
import urllib.parse
from typing import Annotated, Any, Literal

from fastapi import APIRouter, File, Form, HTTPException, Path, Query, Request, UploadFile
from fastapi.responses import Response, StreamingResponse

from app import stream
from app.api.deps import ClientDep, OwnerDep, TwinDep, too_busy
from app.api.errors import unprocessable
from app.api.model import profile_error
from app.api.schemas import COMMON, AnnotationIn, RunsIn, SessionIn, SessionPatch, Text, WhatIfIn, responses
from app.jobs import JobError, JobsBusy, JobTimeout
from app.profiles import ProfileError, Profiles
from app.session import compare as cmp
from app.session import export, tracker
from app.session import smooth as smoothing
from app.session.faults import BadInput, Conflict, NotFound
from app.session.store import Store
from app.twin import Twin
from model import FishParams

router = APIRouter(prefix="/api", tags=["sessions"])
READ = responses(*COMMON, 404, 409)
CHANGE = responses(*COMMON, 404, 409, 503, 507)


def _store(request: Request) -> Store:
    store: Store = request.app.state.store
    return store


async def _job(request: Request, target: str, *args: Any, timeout_s: float, owner: str, too_long: str) -> Any:
    """A worker job's result; its failure as the HTTP answer: the job's own error with its
    status (422 by default), ``too_long`` past its limit (422), 429 when no slot is free."""
    try:
        return await request.app.state.jobs.run(target, *args, timeout_s=timeout_s, owner=owner)
    except JobError as exc:
        raise HTTPException(exc.status or 422, detail={"msg": str(exc)}) from None
    except JobTimeout:
        raise HTTPException(422, detail={"msg": too_long}) from None
    except JobsBusy as exc:
        raise too_busy(exc) from None


def _event(twin: Twin, state: str, session_id: int, **fields: Any) -> None:
    twin.emit(stream.SessionEvent(source="live", wall_s=time.time(), state=state, session_id=session_id, **fields))


# --- recording ---------------------------------------------------------------------------------
@router.post("/sessions", status_code=201, responses=CHANGE)
async def start_session(body: SessionIn, request: Request, twin: TwinDep, client: ClientDep) -> dict[str, Any]:
    """Start recording the live stream as a new session (needs control; 409 if one is recording)."""
    twin.control.check(client)
    sid = await twin.start_recording(body.name or "session", body.notes)
    info: dict[str, Any] = await asyncio.to_thread(_store(request).get, sid)
    return info


@router.post("/sessions/{session_id}/stop", responses=CHANGE)
async def stop_session(session_id: int, request: Request, twin: TwinDep, client: ClientDep) -> dict[str, Any]:
    """Stop recording (needs control). A recording a storage fault already stopped answers with
    the session as kept, and where it was cut."""
    twin.control.check(client)
    store, recorder = _store(request), request.app.state.recorder
    if recorder.session_id != session_id:
        info: dict[str, Any] = await asyncio.to_thread(store.get, session_id)
        if info.get("cut_reason"):
            return info
        raise Conflict(f"session {session_id} is not recording (it is {info['state']})")
    await recorder.stop()
    _event(twin, "done", session_id)
    twin.publish_status()
    done: dict[str, Any] = await asyncio.to_thread(store.get, session_id)
    return done


# --- reading -----------------------------------------------------------------------------------
@router.get("/sessions", responses=responses(*COMMON, 409, 503))
async def list_sessions(request: Request) -> dict[str, Any]:
    """Every session: name, notes, state, start, duration, sample count, the gaits used, the model."""
    return {"sessions": await asyncio.to_thread(_store(request).sessions)}


@router.get("/sessions/{session_id}", responses=READ)
async def get_session(session_id: int, request: Request) -> dict[str, Any]:
    """One session with its robot, model, timeline marks (gait changes, stops, link drops) and tracks."""
    info: dict[str, Any] = await asyncio.to_thread(_store(request).get, session_id)
    return info


@router.patch("/sessions/{session_id}", responses=CHANGE)
async def patch_session(
    session_id: int, body: SessionPatch, request: Request, twin: TwinDep, client: ClientDep
) -> dict[str, Any]:
    """Rename a session or change its notes (needs control)."""
    twin.control.check(client)
    info: dict[str, Any] = await asyncio.to_thread(_store(request).update, session_id, body.name, body.notes)
    _event(twin, "renamed", session_id, name=info["name"])
    return info


@router.delete("/sessions/{session_id}", status_code=204, responses=CHANGE)
async def delete_session(session_id: int, request: Request, twin: TwinDep, client: ClientDep) -> Response:
    """Delete a session (needs control); not while it records or a viewer replays it."""
    twin.control.check(client)
    if request.app.state.views.replaying(session_id):
        raise Conflict(f"session {session_id} is being replayed: stop the replay first")
    await asyncio.to_thread(_store(request).delete, session_id)
    _event(twin, "deleted", session_id)
    return Response(status_code=204)


@router.get("/sessions/{session_id}/data", responses=READ)
async def session_data(
    session_id: int,
    request: Request,
    t0: Annotated[float | None, Query(allow_inf_nan=False, description="session time, s")] = None,
    t1: Annotated[float | None, Query(allow_inf_nan=False)] = None,
    max_points: Annotated[int, Query(ge=10, le=100_000)] = 2000,
) -> dict[str, Any]:
    """The chart channels over [t0, t1] (session time), decimated to at most ``max_points``
    per channel: the min and the max of each bucket, so peaks are kept."""
    window: dict[str, Any] = await asyncio.to_thread(_store(request).window, session_id, t0, t1, max_points)
    return window


def _filename(session: dict[str, Any], suffix: str) -> dict[str, str]:
    """Content-Disposition naming the file after the session: fintwin-3-tank-run-2.csv."""
    slug = re.sub(r"[^A-Za-z0-9]+", "-", session["name"]).strip("-").lower()[:60]
    stem = f"fintwin-{session['id']}" + (f"-{slug}" if slug else "")
    full = f"fintwin-{session['id']}-{session['name'][:60]}{suffix}"
    return {
        "Content-Disposition": f'attachment; filename="{stem}{suffix}"; '
        f"filename*=UTF-8''{urllib.parse.quote(full, safe='')}"
    }


@router.get("/sessions/{session_id}/export", responses=READ)
async def export_session(
    session_id: int,
    request: Request,
    format: Annotated[str, Query(pattern="^(csv|mcap)$")] = "csv",
    table: Annotated[str, Query(pattern="^(samples|comparison)$")] = "samples",
) -> Response:
    """``csv``: the samples (one row per IMU line, measured and predicted, the fin angles, the
    video tracks), units in the header; ``table=comparison`` the phase folding and metrics per
    gait segment. ``mcap``: the session's stream messages, one channel per message type (opens
    in Foxglove). A damaged session answers 409, never a file cut short."""
    store = _store(request)
    info = await asyncio.to_thread(store.get, session_id)
    await asyncio.to_thread(store.check_readable, session_id)
    if format == "mcap":

        def mcap() -> bytes:
            return export.mcap_bytes(store, session_id, cmp.plain(cmp.compare(store, session_id)))

        body = await asyncio.to_thread(mcap)
        return Response(body, media_type="application/octet-stream", headers=_filename(info, ".mcap"))
    if table == "comparison":
        body = await asyncio.to_thread(lambda: export.comparison_csv(cmp.compare(store, session_id)))
        return Response(body, media_type="text/csv", headers=_filename(info, "-comparison.csv"))
    return StreamingResponse(
        export.csv_chunks(store, session_id), media_type="text/csv", headers=_filename(info, ".csv")
    )


async def _what_if_params(request: Request, body: WhatIfIn, loc: list[Any]) -> FishParams:
    if body.profile is not None:
        profiles: Profiles = request.app.state.profiles
        try:
            return (await asyncio.to_thread(profiles.get, body.profile)).params
        except ProfileError as exc:
            raise profile_error(exc, loc + ["profile"]) from None
    return FishParams.variant_with(body.variant, body.params)


# --- comparison --------------------------------------------------------------------------------
@router.get("/sessions/{session_id}/compare", responses=READ)
async def compare_session(session_id: int, request: Request) -> dict[str, Any]:
    """Model against measurement for forward and lateral acceleration and yaw rate: RMSE,
    correlation and peak ratios, overall and per gait segment; the stroke-phase folding of the
    longest segment; the video tracks' speed against the predicted speed."""
    store = _store(request)
    return cmp.plain(await asyncio.to_thread(cmp.compare, store, session_id))


@router.post("/sessions/{session_id}/whatif", responses=READ)
async def what_if(
    session_id: int, body: WhatIfIn, request: Request, max_points: Annotated[int, Query(ge=10, le=100_000)] = 2000
) -> dict[str, Any]:
    """Re-run the prediction over the recorded session with another variant, parameters or a
    profile: its comparison, and its forward acceleration decimated like /data (``what_if``).
    409 for a session without samples."""
    store = _store(request)
    params = await _what_if_params(request, body, [])
    info = await asyncio.to_thread(store.get, session_id)
    if not info["samples"]:
        raise Conflict(f"session {session_id} has no samples to re-run the prediction over")
    result = await asyncio.to_thread(cmp.compare, store, session_id, params)
    out = cmp.plain(result)
    out["model"]["profile"] = body.profile
    out["what_if"] = await asyncio.to_thread(cmp.decimated, store, session_id, result["prediction"], max_points)
    return out


# --- runs side by side -----------------------------------------------------------------------------
@router.post("/compare/runs", responses=READ, response_model=None)
async def compare_runs(
    body: RunsIn, request: Request, format: Annotated[str, Query(pattern="^(json|csv)$")] = "json"
) -> dict[str, Any] | Response:
    """Two or more runs overlaid on one time axis (a session, or a what-if of one): aligned by
    session time, the robot's clock, or an event of each run (``event``: a gait change, an
    annotation, a mark) at 0, each shifted by its ``offset_s``. Per run: its channels decimated
    to ``max_points``, its phase-folded cycle (mean and spread per phase bin) and the mean, RMS,
    peak, min and max of each channel over [t0, t1] of the shared axis. ``format=csv``: those
    statistics as CSV. 404 for an unknown session, 422 naming the run and field at fault."""
    if body.t0 is not None and body.t1 is not None and body.t1 <= body.t0:
        raise unprocessable(["t1"], "t1 must be after t0", body.t1)
    store = _store(request)
    channels: list[str] = list(dict.fromkeys(body.channels))
    runs = []
    for i, run in enumerate(body.runs):
        params = None if run.what_if is None else await _what_if_params(request, run.what_if, ["runs", i, "what_if"])
        label = run.label
        if params is not None and label is None:
            label = f"#{run.session_id} what-if: {run.what_if.profile or run.what_if.variant}"  # type: ignore[union-attr]
        if body.align == "event" and run.event is None:
            raise unprocessable(["runs", i, "event"], "align 'event' needs each run's event (e.g. gait:0)")
        try:
            runs.append(
                await asyncio.to_thread(
                    cmp.run_series,
                    store,
                    run.model_dump(),
                    body.align,
                    channels,
                    body.t0,
                    body.t1,
                    body.max_points,
                    params,
                    label,
                )
            )
        except cmp.RunError as exc:
            raise unprocessable(["runs", i, *exc.loc], str(exc)) from None
    result = {
        "align": body.align,
        "channels": {c: cmp.RUN_CHANNELS[c] for c in channels},
        "t0": body.t0,
        "t1": body.t1,
        "runs": runs,
    }
    if format == "csv":
        return Response(
            cmp.runs_csv(result),
            media_type="text/csv",
            headers={"Content-Disposition": 'attachment; filename="fintwin-runs.csv"'},
        )
    return result


# --- annotations -------------------------------------------------------------------------------
LIVE_NOTE_S = 60.0  # a live note may point this far back in robot time
LIVE_LEAD_S = 2.0  # ... and this far ahead of the last sample the recorder has taken


def _annotation_event(twin: Twin, action: Literal["added", "deleted"], a: dict[str, Any]) -> None:
    twin.emit(
        stream.AnnotationEvent(
            source="live",
            wall_s=time.time(),
            action=action,
            session_id=a["session_id"],
            annotation_id=a["id"],
            sess_s=a["sess_s"],
            t_s=a["t_s"],
            author=a["author"],
            text=a["text"],
        )
    )


@router.get("/sessions/{session_id}/annotations", responses=READ)
async def list_annotations(session_id: int, request: Request) -> dict[str, Any]:
    """A session's annotations in time order: id, sess_s (session time), t_s (robot time), wall_s, author, text."""
    return {"annotations": await asyncio.to_thread(_store(request).annotations, session_id)}


@router.post("/sessions/{session_id}/annotations", status_code=201, responses=CHANGE)
async def add_annotation(
    session_id: int, body: AnnotationIn, request: Request, twin: TwinDep, client: ClientDep
) -> dict[str, Any]:
    """Drop a time-stamped note on a session (needs control). Give ``session_s`` (a replay's
    position), or ``t_s`` (the live robot time the note was begun at; the session must be the one
    recording, and the time within its last minute), or neither for the recording's time now.
    422 names what is wrong: empty or over 500 characters, control characters, a time outside
    the session; 409 past 1000 notes in a session."""
    twin.control.check(client)
    if body.session_s is not None and body.t_s is not None:
        raise unprocessable(["t_s"], "give session_s or t_s, not both")
    recorder = request.app.state.recorder
    recording = recorder.session_id == session_id
    sess_s, t_s, until_s = body.session_s, None, (recorder.now_s if recording else None)
    if sess_s is None:
        if not recording:
            await asyncio.to_thread(_store(request).get, session_id)  # 404 for no such session
            raise unprocessable(
                ["session_s"], f"session {session_id} is not recording: give session_s, the session time to annotate"
            )
        last = recorder.last_robot_t
        if body.t_s is None:
            sess_s, t_s = recorder.now_s, last
        else:
            # a page may hold a sample the recorder has not taken yet (it batches): LIVE_LEAD_S ahead is now
            if last is None or not -LIVE_LEAD_S <= last - body.t_s <= LIVE_NOTE_S:
                raise unprocessable(
                    ["t_s"],
                    f"robot time {body.t_s:g} s is not within the recording's last "
                    f"{LIVE_NOTE_S:g} s" + ("" if last is None else f" (its robot time is {last:g} s)"),
                    body.t_s,
                )
            sess_s, t_s = recorder.session_time(body.t_s), body.t_s
            until_s = max(recorder.now_s, sess_s)
    holder = twin.control.holder
    author = holder.label if holder is not None and holder.client_id == client else (client or "anonymous")
    try:
        a: dict[str, Any] = await asyncio.to_thread(
            _store(request).add_annotation, session_id, sess_s, author, body.text, t_s, until_s
        )
    except BadInput as exc:
        raise unprocessable(["session_s" if body.t_s is None else "t_s"], str(exc), sess_s) from None
    _annotation_event(twin, "added", a)
    return a


@router.delete("/sessions/{session_id}/annotations/{annotation_id}", responses=CHANGE)
async def delete_annotation(
    session_id: int,
    request: Request,
    twin: TwinDep,
    client: ClientDep,
    annotation_id: int = Path(ge=1, le=(1 << 63) - 1),
) -> dict[str, Any]:
    """Delete an annotation (needs control); answers with the one deleted."""
    twin.control.check(client)
    a: dict[str, Any] = await asyncio.to_thread(_store(request).delete_annotation, session_id, annotation_id)
    _annotation_event(twin, "deleted", a)
    return a


# --- video tracks ------------------------------------------------------------------------------
@router.post("/sessions/{session_id}/tracks", status_code=201, responses=responses(*COMMON, 404, 409, 415, 429))
async def import_track(
    session_id: int,
    request: Request,
    twin: TwinDep,
    client: ClientDep,
    owner: OwnerDep,
    file: UploadFile = File(...),
    offset_s: float | None = Form(None),
    name: Text | None = Form(None, max_length=200),
) -> dict[str, Any]:
    """Import a Tracker CSV (t, x, y in s and m; needs control). Velocity and acceleration come
    from a Savitzky-Golay filter; the track is aligned by ``offset_s`` (session time = track time +
    offset) or, without one, by cross-correlating its forward acceleration with the IMU's. The
    work is bounded and done in a worker process with a time limit (one at a time per client:
    429 with Retry-After while your own job runs, or when every worker is busy)."""
    twin.control.check(client)
    store = _store(request)
    data = await file.read(tracker.MAX_BYTES + 1)
    if len(data) > tracker.MAX_BYTES:
        raise HTTPException(413, detail={"msg": f"the file is over {tracker.MAX_BYTES // (1 << 20)} MB"})
    a = await asyncio.to_thread(lambda: (store.get(session_id), store.array(session_id, ("sess_s", "ax")))[1])
    filename = (file.filename or "track.csv")[:200]
    result = await _job(
        request,
        "app.session.tracker:compute",
        data,
        filename,
        a[:, 0],
        a[:, 1],
        offset_s,
        timeout_s=20.0,
        owner=owner,
        too_long="the track took too long to compute: is it a Tracker export?",
    )
    out = await asyncio.to_thread(tracker.store_track, store, session_id, result, filename, name)
    _event(twin, "track", session_id, name=out["name"])
    return out


@router.get("/sessions/{session_id}/tracks/{track_id}", responses=READ)
async def get_track(session_id: int, track_id: int, request: Request) -> dict[str, Any]:
    """A track's points in session time: x, y (m), velocity, acceleration, forward acceleration."""
    tracks = await asyncio.to_thread(_store(request).tracks, session_id)
    t = next((t for t in tracks if t["id"] == track_id), None)
    if t is None:
        raise NotFound(f"session {session_id} has no track {track_id}")
    p = t["points"]
    names = ("t_s", "x_m", "y_m", "vx_m_s", "vy_m_s", "ax_m_s2", "ay_m_s2", "a_forward_m_s2")
    cols = {n: p[:, i].round(6).tolist() for i, n in enumerate(names)}
    cols["t_s"] = (p[:, 0] + t["offset_s"]).round(6).tolist()
    return {**{k: v for k, v in t.items() if k != "points"}, "points": cols}


@router.get("/sessions/{session_id}/smoothed", responses=responses(*COMMON, 404, 409, 422, 429))
async def smoothed(
    session_id: int,
    request: Request,
    owner: OwnerDep,
    track: Annotated[int | None, Query(ge=1, description="a track's id (default: the last)")] = None,
    sigma_m: Annotated[
        float, Query(ge=1e-4, le=1.0, description="the track's position error, m")
    ] = smoothing.DEFAULT_SIGMA_M,
    start: Annotated[
        str | None,
        Query(max_length=100, description="a variant or profile (default: the model that predicted the session)"),
    ] = None,
    from_s: Annotated[float | None, Query(ge=-1e9, le=1e9)] = None,
    to_s: Annotated[float | None, Query(ge=-1e9, le=1e9)] = None,
) -> dict[str, Any]:
    """The session smoothed (docs/sessions.md, "Smoothed"): the estimator forward over its IMU
    samples with the track's positions as fixes, then the unscented RTS smoother backwards; per
    instant (session time) the path, heading, surge, sway and speed with one standard
    deviation, and the smoothed path's RMS distance from the track. At most
    300 s of robot time at once (the track's span by default). Work in a worker process with a
    time limit (429 with Retry-After while your own job runs or every worker is busy)."""
    smoothed: dict[str, Any] = await _job(
        request,
        "app.session.smooth:smooth_job",
        str(_store(request).data_dir),
        session_id,
        start,
        track,
        sigma_m,
        from_s,
        to_s,
        timeout_s=180.0,
        owner=owner,
        too_long="smoothing took too long: ask for a shorter window (from_s, to_s)",
    )
    return smoothed
