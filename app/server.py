"""The application factory. The lifespan starts, in order: the hub, the session store with its
recorder and replay, the twin (the robot link and the predictor) and the 3D view; it stops
them in reverse (a session still recording is closed as done)."""

from __future__ import annotations

import asyncio
import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from app import __version__
from app.api import dashboard, live, model, robot, sessions
from app.config import Settings
from app.hub import Hub
from app.session.recorder import Recorder, record_on_connect
from app.session.replay import Replay
from app.session.store import Store
from app.twin import Twin

log = logging.getLogger("fintwin")

DESCRIPTION = """The live digital twin of a pectoral-fin robotic fish: the robot link, the gait,
the model's prediction, and the sessions. The websocket stream is at `/ws/live` (see docs/api.md).
Errors: 401 no token, 409 control held by another client or a read-only link, 422 a bad field
(named in `detail[].loc`), 502 the robot refused (its reason), 503 the link is down, 504 no ACK."""


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings.from_env()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        hub = Hub()
        twin = Twin(settings, hub)
        store = await asyncio.to_thread(Store.open, settings.data_dir)
        recorder = Recorder(store, hub)
        replay = Replay(store, hub, on_mode=twin.set_mode)
        twin.recorder, twin.replay = recorder, replay
        app.state.hub, app.state.twin, app.state.scene = hub, twin, None
        app.state.store, app.state.recorder, app.state.replay = store, recorder, replay
        auto = asyncio.create_task(record_on_connect(recorder, hub, twin)) if settings.record else None
        await twin.start()
        if settings.viser:
            from app.view3d import Scene3D

            scene = Scene3D(hub, twin.params, settings.host, settings.viser_port)
            await scene.start()
            app.state.scene = scene
        try:
            yield
        finally:
            if auto is not None:
                auto.cancel()
            await replay.stop(publish=False)
            if app.state.scene is not None:
                await app.state.scene.stop()
            await recorder.stop()
            await twin.stop()
            hub.close()

    app = FastAPI(title="fintwin", version=__version__, description=DESCRIPTION, lifespan=lifespan)
    app.state.settings = settings
    app.include_router(robot.router)
    app.include_router(model.router)
    app.include_router(sessions.router)
    app.include_router(live.router)
    app.include_router(dashboard.router)
    app.mount("/static", StaticFiles(directory=dashboard.static_dir()), name="static")
    return app
