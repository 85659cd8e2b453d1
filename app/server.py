"""The application factory. The lifespan starts, in order: the hub, the twin (the robot link
and the predictor), the 3D view, and the session recorder; it stops them in reverse."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from app import __version__
from app.api import dashboard, live, model, robot
from app.config import Settings
from app.hub import Hub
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
        app.state.hub, app.state.twin, app.state.scene = hub, twin, None
        await twin.start()
        if settings.viser:
            from app.view3d import Scene3D

            scene = Scene3D(hub, twin.params, settings.host, settings.viser_port)
            await scene.start()
            app.state.scene = scene
        try:
            yield
        finally:
            if app.state.scene is not None:
                await app.state.scene.stop()
            await twin.stop()
            hub.close()

    app = FastAPI(title="fintwin", version=__version__, description=DESCRIPTION, lifespan=lifespan)
    app.state.settings = settings
    app.include_router(robot.router)
    app.include_router(model.router)
    app.include_router(live.router)
    app.include_router(dashboard.router)
    app.mount("/static", StaticFiles(directory=dashboard.static_dir()), name="static")
    return app
