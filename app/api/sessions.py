"""Sessions: record, list, read, export, import video tracks, compare; and replay."""

from __future__ import annotations

import asyncio
import math
from typing import Any

from fastapi import APIRouter, File, Form, HTTPException, Query, Request, UploadFile
from fastapi.responses import Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from app.api.deps import Authorized
from app.api.errors import http_error
from app.session import compare as cmp
from app.session import export, tracker
from app.session.store import StoreError
from model import FishParams, ParameterError

router = APIRouter(prefix="/api", dependencies=[Authorized])


class SessionIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"example": {"name": "0.99 Hz rowing", "notes": "tank 2"}})
    name: str = Field("", max_length=200)
    notes: str = Field("", max_length=10_000)


class SessionPatch(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str | None = Field(None, min_length=1, max_length=200)
    notes: str | None = Field(None, max_length=10_000)


class ReplayIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"example": {"session_id": 1, "speed": 2.0, "start_s": 0}})
    session_id: int
    speed: float = Field(1.0, ge=0.1, le=20)
    start_s: float = Field(0.0, ge=0)


class SeekIn(BaseModel):
    t_s: float = Field(ge=0, description="session time: seconds from the session's first sample")


class SpeedIn(BaseModel):
    speed: float = Field(ge=0.1, le=20)


class WhatIfIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"example": {"variant": "extended", "params": {}}})
    variant: str = Field("paper", pattern="^(paper|extended)$")
    params: dict = Field(default_factory=dict)


def _err(exc: Exception) -> HTTPException:
    if isinstance(exc, StoreError):
        return HTTPException(exc.status, detail={"msg": str(exc)})
    if isinstance(exc, tracker.TrackError):
        return HTTPException(exc.status, detail={"msg": str(exc)})
    return http_error(exc)


def _state(request: Request):
    return request.app.state


# --- recording ---------------------------------------------------------------------------------
@router.post("/sessions", tags=["sessions"], status_code=201)
async def start_session(body: SessionIn, request: Request) -> dict:
    """Start recording the live stream as a new session (409 if one is recording)."""
    st = _state(request)
    try:
        sid = await st.twin.start_recording(body.name or "session", body.notes)
    except StoreError as exc:
        raise _err(exc) from None
    return st.store.get(sid)


@router.post("/sessions/{session_id}/stop", tags=["sessions"])
async def stop_session(session_id: int, request: Request) -> dict:
    st = _state(request)
    if st.recorder.session_id != session_id:
        try:
            state = st.store.state(session_id)
        except StoreError as exc:
            raise _err(exc) from None
        raise HTTPException(409, detail={"msg": f"session {session_id} is not recording (it is {state})"})
    await st.recorder.stop()
    st.twin.event("session", state="done", session_id=session_id)
    st.twin.publish_status()
    return st.store.get(session_id)


# --- reading -----------------------------------------------------------------------------------
@router.get("/sessions", tags=["sessions"])
def list_sessions(request: Request) -> dict:
    """Every session: name, notes, state, start, duration, sample count, the gaits used."""
    return {"sessions": _state(request).store.list()}


@router.get("/sessions/{session_id}", tags=["sessions"])
def get_session(session_id: int, request: Request) -> dict:
    """One session with its robot, model, timeline marks (gait changes, stops, link drops) and tracks."""
    try:
        return _state(request).store.get(session_id)
    except StoreError as exc:
        raise _err(exc) from None


@router.patch("/sessions/{session_id}", tags=["sessions"])
def patch_session(session_id: int, body: SessionPatch, request: Request) -> dict:
    try:
        return _state(request).store.update(session_id, body.name, body.notes)
    except StoreError as exc:
        raise _err(exc) from None


@router.delete("/sessions/{session_id}", tags=["sessions"], status_code=204)
def delete_session(session_id: int, request: Request) -> Response:
    st = _state(request)
    if st.replay.active and st.replay.session["id"] == session_id:
        raise HTTPException(409, detail={"msg": f"session {session_id} is being replayed: stop the replay first"})
    try:
        st.store.delete(session_id)
    except StoreError as exc:
        raise _err(exc) from None
    return Response(status_code=204)


@router.get("/sessions/{session_id}/data", tags=["sessions"])
def session_data(session_id: int, request: Request, t0: float | None = Query(None, description="session time, s"),
                 t1: float | None = Query(None), max_points: int = Query(2000, ge=10, le=100_000)) -> dict:
    """The chart channels over [t0, t1] (session time), decimated to at most ``max_points``
    per channel: the min and the max of each bucket, so peaks are kept."""
    for v, name in ((t0, "t0"), (t1, "t1")):
        if v is not None and not math.isfinite(v):
            raise HTTPException(422, detail=[{"loc": ["query", name], "msg": "must be a number", "type": "value_error"}])
    try:
        return _state(request).store.window(session_id, t0, t1, max_points)
    except StoreError as exc:
        raise _err(exc) from None


@router.get("/sessions/{session_id}/export", tags=["sessions"])
def export_session(session_id: int, request: Request, format: str = Query("csv", pattern="^(csv|mcap)$"),
                   table: str = Query("samples", pattern="^(samples|comparison)$")):
    """``csv``: the samples (one row per IMU line, measured and predicted, the fin angles, the
    video tracks), units in the header; ``table=comparison`` the phase folding and metrics per
    gait segment. ``mcap``: everything, one channel per kind, JSON schemas (opens in Foxglove)."""
    store = _state(request).store
    try:
        store.get(session_id)
    except StoreError as exc:
        raise _err(exc) from None
    stem = f"fintwin-session-{session_id}"
    if format == "mcap":
        body = export.mcap_bytes(store, session_id, _jsonable(cmp.compare(store, session_id)))
        return Response(body, media_type="application/octet-stream",
                        headers={"Content-Disposition": f'attachment; filename="{stem}.mcap"'})
    if table == "comparison":
        body = export.comparison_csv(cmp.compare(store, session_id))
        return Response(body, media_type="text/csv", headers={"Content-Disposition": f'attachment; filename="{stem}-comparison.csv"'})
    return StreamingResponse(export.csv_chunks(store, session_id), media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="{stem}.csv"'})


# --- comparison --------------------------------------------------------------------------------
def _jsonable(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if k != "prediction"}


@router.get("/sessions/{session_id}/compare", tags=["sessions"])
def compare_session(session_id: int, request: Request) -> dict:
    """RMSE, correlation and peak ratios of predicted against measured forward acceleration,
    overall and per gait segment, and the stroke-phase folding of the longest segment."""
    try:
        return _jsonable(cmp.compare(_state(request).store, session_id))
    except StoreError as exc:
        raise _err(exc) from None


@router.post("/sessions/{session_id}/whatif", tags=["sessions"])
def what_if(session_id: int, body: WhatIfIn, request: Request,
            max_points: int = Query(2000, ge=10, le=100_000)) -> dict:
    """Re-run the prediction over the recorded session with another variant or parameters:
    its comparison, and its forward acceleration decimated like /data (``what_if``)."""
    store = _state(request).store
    try:
        params = FishParams.variant_with(body.variant, body.params)
        result = cmp.compare(store, session_id, params)
    except (StoreError, ParameterError) as exc:
        raise _err(exc) from None
    out = _jsonable(result)
    out["what_if"] = cmp.decimated(store, session_id, result["prediction"], max_points)
    return out


# --- video tracks ------------------------------------------------------------------------------
@router.post("/sessions/{session_id}/tracks", tags=["sessions"], status_code=201)
async def import_track(session_id: int, request: Request, file: UploadFile = File(...),
                       offset_s: float | None = Form(None), name: str | None = Form(None)) -> dict:
    """Import a Tracker CSV (t, x, y in s and m). Velocity and acceleration come from a
    Savitzky-Golay filter; the track is aligned by ``offset_s`` (session time = track time +
    offset) or, without one, by cross-correlating its forward acceleration with the IMU's."""
    store = _state(request).store
    length = request.headers.get("content-length")
    if length and length.isdigit() and int(length) > tracker.MAX_BYTES + 64 * 1024:
        raise HTTPException(413, detail={"msg": "the file is over 20 MB"})
    data = await file.read(tracker.MAX_BYTES + 1)
    try:
        return await asyncio.to_thread(tracker.import_into, store, session_id, data, file.filename or "track.csv",
                                       offset_s, name)
    except (StoreError, tracker.TrackError) as exc:
        raise _err(exc) from None


@router.get("/sessions/{session_id}/tracks/{track_id}", tags=["sessions"])
def get_track(session_id: int, track_id: int, request: Request) -> dict:
    """A track's points in session time: x, y (m), velocity, acceleration, forward acceleration."""
    try:
        tracks = _state(request).store.tracks(session_id)
    except StoreError as exc:
        raise _err(exc) from None
    t = next((t for t in tracks if t["id"] == track_id), None)
    if t is None:
        raise HTTPException(404, detail={"msg": f"session {session_id} has no track {track_id}"})
    p = t["points"]
    names = ("t_s", "x_m", "y_m", "vx_m_s", "vy_m_s", "ax_m_s2", "ay_m_s2", "a_forward_m_s2")
    cols = {n: p[:, i].round(6).tolist() for i, n in enumerate(names)}
    cols["t_s"] = (p[:, 0] + t["offset_s"]).round(6).tolist()
    return {**{k: v for k, v in t.items() if k != "points"}, "points": cols}


# --- replay ------------------------------------------------------------------------------------
@router.get("/replay", tags=["replay"])
def replay_status(request: Request) -> dict:
    return {"replay": _state(request).replay.status()}


@router.post("/replay", tags=["replay"])
async def start_replay(body: ReplayIn, request: Request) -> dict:
    """Play a session into the live stream (``source`` "replay"); nothing is sent to the robot."""
    try:
        return {"replay": await _state(request).replay.start(body.session_id, body.speed, body.start_s)}
    except StoreError as exc:
        raise _err(exc) from None


async def _control(request: Request, action: str, *args) -> dict:
    try:
        return {"replay": getattr(_state(request).replay, action)(*args)}
    except StoreError as exc:
        raise _err(exc) from None


@router.post("/replay/pause", tags=["replay"])
async def pause_replay(request: Request) -> dict:
    return await _control(request, "pause")


@router.post("/replay/resume", tags=["replay"])
async def resume_replay(request: Request) -> dict:
    return await _control(request, "resume")


@router.post("/replay/seek", tags=["replay"])
async def seek_replay(body: SeekIn, request: Request) -> dict:
    """Jump to ``t_s`` seconds from the session's start."""
    return await _control(request, "seek", body.t_s)


@router.post("/replay/speed", tags=["replay"])
async def speed_replay(body: SpeedIn, request: Request) -> dict:
    return await _control(request, "set_speed", body.speed)


@router.post("/replay/stop", tags=["replay"])
async def stop_replay(request: Request) -> dict:
    await _state(request).replay.stop()
    return {"replay": None}
