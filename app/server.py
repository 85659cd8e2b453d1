"""The application factory. The lifespan starts, in order: the hub, the session store with its
recorder, the viewers, the worker processes, the twin (the robot link and the predictor) and
the 3D view; it stops them in reverse (a session still recording is closed as done).

Every request and websocket passes ``app.api.security.Security`` first (peer, Host, Origin,
token, size); every error answer has the documented shape (``app.api.errors``).
"""

from __future__ import annotations

import asyncio
import gc
import logging
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from app import __version__, logs, stream
from app.api import calibration, dashboard, errors, lab, live, model, replay, robot, sessions, view3d
from app.api.schemas import responses
from app.api.security import Security
from app.calibrate import FitJobs, LiveCalibration
from app.config import Settings
from app.hub import Hub
from app.jobs import Jobs
from app.predictor import ESTIMATOR_READY
from app.profiles import ProfileError, Profiles
from app.session.faults import StoreOpenError
from app.session.recorder import Recorder, record_on_connect
from app.session.store import Store
from app.twin import Twin
from app.views import Views
from model import FishParams
from model.estimator import EstimatorNoise

log = logging.getLogger("fintwin")

DESCRIPTION = """The live digital twin of a pectoral-fin robotic fish: the robot link, the gait,
the model's prediction, calibration, and the sessions. The websocket stream is at `/ws/live`
(docs/api.md; its messages' JSON Schema is docs/stream.schema.json). Errors: 400 a Host that is
not this server, 401 no token, 403 another web page's origin, 404 unknown, 409 control held by
another client (or busy, or damaged), 413 too large, 422 a bad field (named in `detail[].loc`),
502 the robot refused (its reason), 503 the link is down, 504 no ACK, 507 the disk is full."""


def initial_model(
    settings: Settings, profiles: Profiles
) -> tuple[FishParams, str | None, tuple[float, float, float] | None, EstimatorNoise | None]:
    """The prediction's model at start: the profile named in the settings (and the IMU biases
    and sensor noise its fit measured), or the variant."""
    if settings.profile:
        prof = profiles.get(settings.profile)
        return prof.params, settings.profile, prof.biases, prof.noise
    return FishParams.variant(settings.variant), None, None, None


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        hub = Hub()
        try:
            store = await asyncio.to_thread(Store.open, settings.data_dir)
            profiles = Profiles(settings.data_dir)
            params, profile, biases, noise = await asyncio.to_thread(initial_model, settings, profiles)
        except (StoreOpenError, ProfileError) as exc:
            app.state.startup_error = f"fintwin cannot start: {exc}"  # one line: OneLineStartup
            raise
        twin = Twin(settings, hub, params, profile, biases, noise)
        await asyncio.to_thread(twin.predictor.warm_up)
        recorder = Recorder(store, hub)
        twin.recorder = recorder
        views = Views(hub, store)
        jobs = Jobs()
        fits = FitJobs(hub, jobs, settings.data_dir)
        live_fit = LiveCalibration(twin, hub, jobs, every_s=settings.refit_s)

        def on_cut(session_id: int, cut_s: float | None, reason: str) -> None:
            twin.emit(
                stream.SessionEvent(
                    source="live", wall_s=time.time(), state="cut", session_id=session_id, detail=reason
                )
            )
            asyncio.get_running_loop().create_task(stop_cut(session_id))

        async def stop_cut(session_id: int) -> None:
            if recorder.session_id == session_id:
                await recorder.stop()
            twin.publish_status()

        recorder.on_cut = on_cut
        app.state.hub, app.state.twin, app.state.scene, app.state.views = hub, twin, None, views
        app.state.store, app.state.recorder, app.state.profiles, app.state.jobs = store, recorder, profiles, jobs
        app.state.fits, app.state.live_fit = fits, live_fit
        warm = asyncio.create_task(jobs.warm_up(ESTIMATOR_READY.is_set), name="jobs-warm-up")
        auto = asyncio.create_task(record_on_connect(recorder, hub, twin)) if settings.record else None
        await twin.start()
        if settings.refit_s > 0:
            live_fit.start()
        if settings.viser:
            from app.view3d import Scene3D

            # loopback only, whatever --host says: the network reaches it through /viser/ (app.api.view3d)
            scene = Scene3D(hub, twin.params, "127.0.0.1", settings.viser_port)
            await scene.start()
            app.state.scene = views.scene = scene
        # Everything made so far (the modules, the app, the model) lives as long as the server:
        # frozen out of the collector, a full collection no longer walks it (it held the loop
        # for 60-100 ms once the live stream had run for ~2 s at 1 kHz; docs/benchmarks.md)
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            for task in (auto, warm):
                if task is not None:
                    task.cancel()
            for view in views:
                await views.close(view)
            if app.state.scene is not None:
                await app.state.scene.stop()
            live_fit.stop()
            fits.close()
            await recorder.stop()
            await twin.stop()
            jobs.close()
            hub.close()

    app = FastAPI(
        title="fintwin",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        responses=responses(400, 403, 413),
    )
    app.state.settings = settings
    errors.install(app)
    for r in (robot, model, sessions, calibration, lab, replay, live, dashboard, view3d):
        app.include_router(r.router)
    app.mount("/static", StaticFiles(directory=dashboard.static_dir()), name="static")

    def frame_origin(host_name: str) -> str | None:
        """What the dashboard may frame: the 3D view, on this server's own port (/viser/)."""
        scene = getattr(app.state, "scene", None)
        return None if scene is None or scene.port is None else "'self'"

    app.add_middleware(Security, settings=settings, frame_origin=frame_origin)
    app.add_middleware(OneLineStartup)
    logs.redact_tokens(settings.token)
    return app


class OneLineStartup:
    """When the app cannot start for a reason it knows (a damaged or foreign database, a full
    disk, a missing profile), the server logs that one line, not Starlette's traceback (which
    ``uvicorn app.main:app`` printed whole: 67 lines)."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "lifespan":
            await self.app(scope, receive, send)
            return

        async def sending(message: dict[str, Any]) -> None:
            reason = getattr(scope["app"].state, "startup_error", None) if "app" in scope else None
            if message["type"] == "lifespan.startup.failed" and reason:
                message = {**message, "message": reason}
            await send(message)

        await self.app(scope, receive, sending)
