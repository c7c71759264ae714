"""``create_app(settings)``: the FastAPI app.

Its lifespan owns the MAVLink link, the store and the executor; nothing is built at import.
The web view (``server/static``) is served at ``/`` and uses only the public API.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager, suppress
from pathlib import Path

from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.staticfiles import StaticFiles

from missions.allocators import allocator_names
from policies import make_controller
from server.api import live, missions, plans, streams, vehicles
from server.auth import load_or_create_token
from server.errors import SubmissionError, submission_error_response, validation_error_response
from server.execution.failsafe import FailsafeGuard
from server.mavlink.commands import Commander
from server.mavlink.link import MavlinkLink
from server.mavlink.params import ParamClient
from server.mavlink.router import GroundStationRouter
from server.mavlink.tlog import TlogWriter
from server.mavlink.vehicles import VehicleRegistry
from server.planning import PlanningPool
from server.service import MissionService
from server.settings import Settings
from server.storage import Store

log = logging.getLogger(__name__)
STATIC = Path(__file__).resolve().parent / "static"


def create_app(settings: Settings | None = None) -> FastAPI:
    """A fresh app; nothing is opened until its lifespan starts."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = Store(settings.resolved_database_url())
        interrupted = store.mark_interrupted()
        if interrupted:
            log.warning("%d mission(s) from a previous run marked interrupted", interrupted)
        log.info("allocators: %s", ", ".join(allocator_names()))  # import them before flying
        key = settings.signing_bytes()
        link = MavlinkLink(settings.system_id, settings.component_id, key)
        if key is not None:
            log.info("MAVLink signing on: unsigned or wrongly signed vehicle traffic is ignored")
        registry = VehicleRegistry()
        link.handlers.append(registry.handle)
        tlog = None
        if settings.tlog:
            tlog = TlogWriter(
                settings.data_dir / "tlogs",
                int(settings.tlog_max_mb * 1e6),
                settings.tlog_keep_days * 86400.0,
            )
        if tlog is not None:
            link.handlers.append(tlog)
        await link.open(settings.mavlink)
        router = None
        if settings.gcs_router:
            router = GroundStationRouter(
                link, registry, settings.system_id, settings.component_id, key,
                settings.gcs_peer_timeout_s,
            )  # fmt: skip
            await router.open(settings.gcs_router)
        commander = Commander(
            link,
            registry,
            settings.command_timeout_s,
            settings.command_retries,
            settings.command_wait_max_s,
        )
        planner = PlanningPool(
            settings.plan_workers, settings.plan_queue, settings.plan_time_limit_s,
            settings.plan_nice,
        )  # fmt: skip
        make_controller(settings.controller, settings.near_miss_m)  # a bad one fails at start
        if not await planner.started(settings.plan_start_wait_s):
            log.warning("planning workers not ready yet; the first plans will wait for them")
        failsafe = None
        params = ParamClient(
            link,
            registry,
            settings.command_timeout_s,
            settings.command_retries,
            settings.command_wait_max_s,
        )
        if settings.gcs_failsafe:
            failsafe = FailsafeGuard(
                params,
                registry,
                settings.system_id,
                settings.failsafe_action,
                settings.failsafe_timeout_s,
                heartbeat_s=HEARTBEAT_PERIOD_S,
            )
        service = MissionService(
            settings,
            store,
            registry,
            commander,
            lambda: make_controller(settings.controller, settings.near_miss_m),
            planner,
            failsafe,
            params,
        )
        service.start()
        log.info("controller: %s", settings.controller)
        app.state.settings, app.state.registry, app.state.service = settings, registry, service
        app.state.token = load_or_create_token(settings) if settings.require_token else None
        app.state.link, app.state.router = link, router
        beat = asyncio.get_running_loop().create_task(_heartbeats(commander, router))
        survey = asyncio.get_running_loop().create_task(service.survey_interrupted())
        try:
            yield
        finally:
            survey.cancel()
            await service.stop()  # heartbeating on: the vehicles' failsafe stays quiet meanwhile
            beat.cancel()
            with suppress(asyncio.CancelledError):
                await beat
            with suppress(asyncio.CancelledError):
                await survey
            service.writer.close()
            planner.close()
            link.close()
            if router is not None:
                router.close()
            if tlog is not None:
                tlog.close()
            store.close()

    app = FastAPI(
        title="swarmlink",
        version="0.1.0",
        lifespan=lifespan,
        max_body_size=settings.max_body_bytes,
        description="MAVLink swarm mission server: submit missions, watch them flown.",
    )
    app.add_exception_handler(SubmissionError, submission_error_response)
    app.add_exception_handler(RequestValidationError, validation_error_response)
    app.include_router(missions.router, prefix="/api/v1")
    app.include_router(vehicles.router, prefix="/api/v1")
    app.include_router(plans.router, prefix="/api/v1")
    app.include_router(live.router, prefix="/api/v1")
    app.include_router(streams.router, prefix="/api/v1")
    app.mount("/", StaticFiles(directory=STATIC, html=True), name="web")  # last: routes win
    return app


HEARTBEAT_PERIOD_S = 0.25
"""How often the server heartbeats its vehicles [s, wall]. Four times a second: a vehicle's
failsafe timeout is written in its own seconds, scaled by its clock rate, and rewritten only
when the rate re-measured every 1.5 s has moved by over 10 %; a fleet that speeds up in
between sees the timeout shrink in wall time until then."""
GCS_HEARTBEAT_EVERY = 4
"""The router's heartbeats to ground stations go out every this many (once a second)."""


async def _heartbeats(commander: Commander, router: GroundStationRouter | None) -> None:
    beats = 0
    while True:
        commander.heartbeat()
        if router is not None and beats % GCS_HEARTBEAT_EVERY == 0:
            router.heartbeat()
        beats += 1
        await asyncio.sleep(HEARTBEAT_PERIOD_S)
