"""Mission service: validate against the live fleet, plan, store, fly, record.

The API calls only this. A submission is checked (bounds, connected vehicles,
allocator), planned and stored in one step; anything that fails before the
store commits leaves nothing behind.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from fastapi.responses import JSONResponse

from missions.allocators import allocate, allocator_names
from missions.model import Mission
from policies.base import Controller
from server.execution.executor import Executor, cancel_and_wait
from server.execution.progress import MissionProgress
from server.mavlink.commands import Commander
from server.mavlink.vehicles import VehicleRegistry
from server.settings import Settings
from server.storage import Store

log = logging.getLogger(__name__)

SHUTDOWN_LAND_S = 20.0
"""How long a shutdown waits for the vehicles it told to land to report disarmed [s wall].

Long enough for a landing from take-off altitude at real time; a real vehicle
goes on landing by itself if the wait ends first.
"""


class SubmissionError(Exception):
    """A submission that cannot be accepted; ``status`` is the HTTP code to answer with."""

    def __init__(self, status: int, message: str, loc: list[str | int] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.loc = loc or []


def require_allocator(method: str) -> None:
    """Reject an allocator name the registry does not know (422 on the ``method`` query)."""
    if method not in allocator_names():
        raise SubmissionError(
            422,
            f"unknown allocator {method!r}; known: {', '.join(allocator_names())}",
            ["query", "method"],
        )


def submission_error_response(_request: object, exc: Exception) -> JSONResponse:
    """The HTTP answer to a :class:`SubmissionError`, in FastAPI's error shape for 422."""
    assert isinstance(exc, SubmissionError)
    detail: object = exc.message
    if exc.status == 422:
        detail = [{"loc": exc.loc, "msg": exc.message, "type": "value_error"}]
    return JSONResponse(status_code=exc.status, content={"detail": detail})


class MissionService:
    """Owns the live missions and the one executor that flies them."""

    def __init__(
        self,
        settings: Settings,
        store: Store,
        registry: VehicleRegistry,
        commander: Commander,
        controller: Controller,
    ) -> None:
        self.settings = settings
        self.store = store
        self.registry = registry
        self.executor = Executor(settings, registry, commander, controller, self.record_event)
        self.live: dict[int, MissionProgress] = {}
        self._flying: asyncio.Task[None] | None = None
        self._flown: MissionProgress | None = None
        self._stopping: asyncio.Task[None] | None = None

    def check_bounds(self, mission: Mission) -> None:
        """Reject targets outside the configured flight area (422, naming the target)."""
        s = self.settings
        for i, target in enumerate(mission.targets):
            x, y, z = target.position
            if abs(x) > s.bound_horizontal_m or abs(y) > s.bound_horizontal_m:
                raise SubmissionError(
                    422,
                    f"target {target.id!r} at ({x}, {y}) is outside the "
                    f"±{s.bound_horizontal_m:g} m flight area",
                    ["body", "targets", i, "position"],
                )
            if not s.bound_alt_min_m <= z <= s.bound_alt_max_m:
                raise SubmissionError(
                    422,
                    f"target {target.id!r} altitude {z} m is outside "
                    f"[{s.bound_alt_min_m:g}, {s.bound_alt_max_m:g}] m",
                    ["body", "targets", i, "position"],
                )

    async def submit(
        self, mission: Mission, method: str | None, seed: int
    ) -> tuple[int, dict[str, Any]]:
        """Plan and store ``mission``, then start flying it; returns (id, plan JSON).

        The allocator runs in a worker thread so telemetry keeps flowing while it plans.
        """
        method = method or self.settings.default_allocator
        self._refuse_if_stopping()
        require_allocator(method)
        self.check_bounds(mission)
        if self._busy():
            raise SubmissionError(409, "a mission is already flying; wait for it to finish")
        alive = {v.system_id: v for v in self.registry.alive(self.settings.vehicle_timeout_s)}
        if not alive:
            raise SubmissionError(409, "no vehicle is connected")
        missing = [
            v.id for v in mission.vehicles if v.id not in alive or alive[v.id].position is None
        ]
        if missing:
            raise SubmissionError(
                409, f"vehicles {missing} are not connected (connected: {sorted(alive) or 'none'})"
            )
        planned = mission.with_positions(
            {k: s.position for k, s in alive.items() if s.position}, override=True
        )
        plan = await asyncio.to_thread(
            allocate, planned, method, seed=seed, time_limit_s=self.settings.plan_time_limit_s
        )
        self._refuse_if_stopping()  # again: the server may have been told to stop meanwhile
        if self._busy():  # again: another submission may have started while this one planned
            raise SubmissionError(409, "a mission is already flying; wait for it to finish")
        mission_id = self.store.add_mission(
            mission.name, method, mission.model_dump(mode="json"), plan.model_dump(mode="json"), {}
        )
        progress = MissionProgress.from_plan(mission_id, planned, plan)
        self.live[mission_id] = progress
        self.store.update(mission_id, progress=progress.snapshot())
        self._flown = progress
        self._flying = asyncio.get_running_loop().create_task(self._fly(planned, progress))
        return mission_id, plan.model_dump(mode="json")

    def _refuse_if_stopping(self) -> None:
        if self._stopping is not None:
            raise SubmissionError(503, "the server is shutting down")

    def _busy(self) -> bool:
        return self._flying is not None and not self._flying.done()

    async def _fly(self, mission: Mission, progress: MissionProgress) -> None:
        try:
            await self.executor.fly(mission, progress)
        except asyncio.CancelledError:
            progress.status = "interrupted"
            raise
        except Exception as exc:
            log.exception("mission %d failed", progress.mission_id)
            progress.status = "failed"
            progress.detail = f"internal error: {exc}"
        finally:
            self.store.update(
                progress.mission_id,
                status=progress.status,
                progress=progress.snapshot(),
                results=progress.results(),
            )

    def record_event(
        self,
        progress: MissionProgress,
        kind: str,
        vehicle_id: int | None,
        task_id: str | None,
        detail: str,
    ) -> None:
        """Executor callback: persist the event and the progress snapshot."""
        self.store.add_event(
            progress.mission_id, progress.time_s, kind, vehicle_id, task_id, detail
        )
        self.store.update(progress.mission_id, status=progress.status, progress=progress.snapshot())

    def view(self, mission_id: int) -> dict[str, Any] | None:
        """A mission as the API serves it: stored record, with live progress if flying."""
        row = self.store.mission(mission_id)
        if row is None:
            return None
        live = self.live.get(mission_id)
        progress = live.snapshot() if live is not None else row.progress
        status = live.status if live is not None else row.status
        return {
            "id": row.id,
            "name": row.name,
            "status": status,
            "method": row.method,
            "plan": row.plan,
            "progress": progress,
            "results": live.results() if live is not None and live.finished() else row.results,
            "created_at": row.created_at.isoformat(),
        }

    def begin_stop(self) -> asyncio.Task[None]:
        """Start the shutdown (idempotent): refuse new missions, stop the one in flight, land.

        Called on the event loop as soon as a stop signal arrives, and awaited by the
        app's lifespan on its way out.
        """
        if self._stopping is None:
            self._stopping = asyncio.get_running_loop().create_task(self._stop())
        return self._stopping

    async def stop(self) -> None:
        """Server shutdown (see :meth:`begin_stop`); returns once the fleet is down or given up."""
        await asyncio.shield(self.begin_stop())

    async def _stop(self) -> None:
        """Cancel the flight first (no arm or take-off is sent after it), then land what flies.

        A mission cut short is stored as interrupted, with the vehicles' phases after
        landing; after a finished one only a vehicle still armed (say, one that failed
        in the air) is told to land.
        """
        progress = self._flown
        if progress is None:
            return
        if self._flying is not None:
            await cancel_and_wait([self._flying])
        still_up = await self.executor.land_all(progress, SHUTDOWN_LAND_S)
        if still_up:
            log.warning("vehicles %s still armed after %.0f s", still_up, SHUTDOWN_LAND_S)
        self.store.update(
            progress.mission_id,
            status=progress.status,
            progress=progress.snapshot(),
            results=progress.results(),
        )
