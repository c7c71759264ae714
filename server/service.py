"""Mission service: validate against the live fleet, plan, store, fly, record.

The API calls only this. A submission is checked (bounds, connected vehicles,
allocator), planned and stored in one step; anything that fails before the
store commits leaves nothing behind.

Several missions fly at once on disjoint sets of vehicles, each with its own
executor and controller: a submission naming a vehicle that another mission
holds (planned, running or paused), or one being planned, answers 409. This
rather than a queue: a mission is planned from the vehicles' live positions,
which a queued mission would only learn when its turn came, and a client that
wants to wait can retry on 409. A finished mission leaves memory once stored.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

from missions.allocators import allocator_names
from missions.model import Mission, Target
from missions.plan import Plan
from policies.base import Controller
from server.errors import SubmissionError, submission_error_response
from server.execution.executor import AVOID_ALT_M, Executor, cancel_and_wait
from server.execution.failsafe import FailsafeGuard, saved_from
from server.execution.lifecycle import ACTIVE, FINAL, IllegalTransition, MissionState
from server.execution.progress import MissionProgress
from server.execution.reallocation import Reallocator
from server.mavlink.commands import Commander, CommandError
from server.mavlink.params import ParamClient
from server.mavlink.vehicles import VehicleRegistry
from server.planning import PlanningPool
from server.settings import Settings
from server.storage import Store
from server.validation import require_finite, require_limits
from server.writer import StoreWriter

__all__ = ["MissionService", "SubmissionError", "submission_error_response", "require_allocator"]

log = logging.getLogger(__name__)


def require_allocator(method: str) -> None:
    """Reject an allocator name the registry does not know (422 on the ``method`` query)."""
    if method not in allocator_names():
        raise SubmissionError(
            422,
            f"unknown allocator {method!r}; known: {', '.join(allocator_names())}",
            ["query", "method"],
        )


@dataclass
class Flight:
    """One mission the server holds: what was planned, how it goes, who flies it."""

    mission: Mission
    progress: MissionProgress
    executor: Executor
    task: asyncio.Task[None] | None = None


ACTIONS = {"pause": "paused", "resume": "resumed", "abort": "aborted"}


class MissionService:
    """Owns the live missions, one executor each."""

    def __init__(
        self,
        settings: Settings,
        store: Store,
        registry: VehicleRegistry,
        commander: Commander,
        controllers: Callable[[], Controller],
        planner: PlanningPool,
        failsafe: FailsafeGuard | None = None,
        params: ParamClient | None = None,
    ) -> None:
        self.settings = settings
        self.failsafe = failsafe
        self.params = params
        """Reads each vehicle's limits for the safety filter (None: its defaults)."""
        self.planner = planner
        self.store = store
        self.registry = registry
        self.commander = commander
        self.controllers = controllers
        self.flights: dict[int, Flight] = {}
        self._reserved: set[int] = set()
        """Vehicles named by a submission that is being planned."""
        self._flown: set[int] = set()
        """Vehicles that failed in a finished mission (landed at shutdown if still armed)."""
        self._stopping: asyncio.Task[None] | None = None
        self.writer = StoreWriter()
        """Every database write after a mission's first goes through this one thread."""
        self._snapshots: asyncio.Task[None] | None = None

    def start(self) -> None:
        """Start writing progress snapshots of the flying missions on a timer."""
        self._snapshots = asyncio.get_running_loop().create_task(self._snapshot_loop())

    async def _snapshot_loop(self) -> None:
        while True:
            await asyncio.sleep(self.settings.snapshot_s)
            for mission_id, f in list(self.flights.items()):
                self._write(mission_id, status=f.progress.status.value,
                            progress=f.progress.snapshot())  # fmt: skip

    def _write(self, mission_id: int, **fields: Any) -> None:
        self.writer.submit(partial(self.store.update, mission_id, **fields))

    @property
    def live(self) -> dict[int, MissionProgress]:
        """Progress of every mission in memory (not yet finished and stored)."""
        return {k: f.progress for k, f in self.flights.items()}

    def check_bounds(self, mission: Mission) -> None:
        """Reject targets outside the configured flight area (422, naming the target)."""
        for i, target in enumerate(mission.targets):
            self.check_target(target, ["body", "targets", i, "position"])

    def check_target(self, target: Target, loc: list[str | int]) -> None:
        """422 at ``loc`` if ``target`` lies outside the configured flight area."""
        s = self.settings
        x, y, z = target.position
        if abs(x) > s.bound_horizontal_m or abs(y) > s.bound_horizontal_m:
            raise SubmissionError(
                422,
                f"target {target.id!r} at ({x}, {y}) is outside the "
                f"±{s.bound_horizontal_m:g} m flight area",
                loc,
            )
        if not s.bound_alt_min_m <= z <= s.bound_alt_max_m:
            raise SubmissionError(
                422,
                f"target {target.id!r} altitude {z} m is outside "
                f"[{s.bound_alt_min_m:g}, {s.bound_alt_max_m:g}] m",
                loc,
            )

    def held_vehicles(self) -> dict[int, int]:
        """Vehicle id -> the mission holding it (planned, running or paused)."""
        return {
            k: mission_id
            for mission_id, f in self.flights.items()
            if f.progress.status in ACTIVE
            for k in f.progress.vehicles
        }

    def idle_vehicles(self) -> list[int]:
        """Connected vehicles with a position that no mission holds or is being planned for."""
        held = self.held_vehicles()
        return [
            v.system_id
            for v in self.registry.alive(self.settings.vehicle_timeout_s)
            if v.position is not None and v.system_id not in held
            and v.system_id not in self._reserved
        ]  # fmt: skip

    async def submit(
        self, mission: Mission, method: str | None, seed: int
    ) -> tuple[int, dict[str, Any]]:
        """Plan and store ``mission``, then start flying it; returns (id, plan JSON).

        The allocator runs in the planning pool, so the control tick keeps its period.
        """
        method = method or self.settings.default_allocator
        self._refuse_if_stopping()
        require_allocator(method)
        require_finite(mission)
        require_limits(mission, self.settings.max_vehicles, self.settings.max_tasks)
        self.check_bounds(mission)
        planned = self._on_live_fleet(mission)
        ids = {v.id for v in mission.vehicles}
        self._reserved |= ids
        try:
            plan = await self.planner.plan(planned, method, seed)
            self._refuse_if_stopping()  # again: the server may have been told to stop meanwhile
            mission_id = await asyncio.to_thread(
                self.store.add_mission,
                mission.name,
                method,
                mission.model_dump(mode="json"),
                plan.model_dump(mode="json"),
                {},
            )
            progress = MissionProgress.from_plan(mission_id, planned, plan)
            flight = Flight(planned, progress, self._executor(method, seed))
            self.flights[mission_id] = flight
        finally:
            self._reserved -= ids
        self.record_event(progress, "planned", None, None, f"{method}, {len(plan.routes)} routes")
        flight.task = asyncio.get_running_loop().create_task(self._fly(flight))
        return mission_id, plan.model_dump(mode="json")

    def _on_live_fleet(self, mission: Mission) -> Mission:
        """``mission`` with the vehicles' live positions; 409 for any not free to fly it."""
        alive = {v.system_id: v for v in self.registry.alive(self.settings.vehicle_timeout_s)}
        if not alive:
            raise SubmissionError(409, "no vehicle is connected")
        held = self.held_vehicles()
        taken = {v.id: held[v.id] for v in mission.vehicles if v.id in held}
        if taken:
            which = ", ".join(
                f"vehicle {k} is flying mission {m} ({self.flights[m].progress.status.value})"
                for k, m in sorted(taken.items())
            )
            raise SubmissionError(409, which)
        planning = sorted(v.id for v in mission.vehicles if v.id in self._reserved)
        if planning:
            raise SubmissionError(409, f"vehicles {planning} are named by a mission being planned")
        missing = [
            v.id for v in mission.vehicles if v.id not in alive or alive[v.id].position is None
        ]
        if missing:
            raise SubmissionError(
                409, f"vehicles {missing} are not connected (connected: {sorted(alive) or 'none'})"
            )
        return mission.with_positions(
            {k: s.position for k, s in alive.items() if s.position}, override=True
        )

    def _executor(self, method: str, seed: int) -> Executor:
        budget = self.settings.replan_time_limit_s

        async def replan(sub: Mission) -> Plan:
            return await self.planner.plan(sub, method, seed, budget)

        return Executor(
            self.settings,
            self.registry,
            self.commander,
            self.controllers(),
            self.record_event,
            replan,
            self.failsafe,
            self.params,
        )

    def _refuse_if_stopping(self) -> None:
        if self._stopping is not None:
            raise SubmissionError(503, "the server is shutting down")

    async def _fly(self, flight: Flight, resume: bool = False) -> None:
        progress = flight.progress
        try:
            await flight.executor.fly(flight.mission, progress, resume)
        except asyncio.CancelledError:
            if progress.status not in FINAL:
                progress.status = MissionState.INTERRUPTED
            raise
        except Exception as exc:
            log.exception("mission %d failed", progress.mission_id)
            progress.status = MissionState.FAILED
            progress.detail = f"internal error: {exc}"
        finally:
            self._save(progress)
        self._flown |= {k for k, v in progress.vehicles.items() if v.phase == "failed"}
        await self.writer.flush()
        self.flights.pop(progress.mission_id, None)  # stored: it leaves memory

    def _save(self, progress: MissionProgress) -> None:
        self._write(
            progress.mission_id,
            status=progress.status.value,
            progress=progress.snapshot(),
            results=progress.results(),
        )

    async def control(self, mission_id: int, action: str) -> dict[str, Any]:
        """Pause, resume or abort a mission; 404 unknown, 409 naming the state if illegal."""
        flight = self.flights.get(mission_id)
        if flight is None:
            return await self._control_stored(mission_id, action)
        progress = flight.progress
        if flight.executor.aborting:
            raise SubmissionError(409, f"mission {mission_id} is being aborted")
        try:
            getattr(flight.executor, action)(progress)
        except IllegalTransition as exc:
            raise SubmissionError(
                409, f"mission {mission_id} is {exc.current.value}: it cannot be {ACTIONS[action]}"
            ) from None
        self._write(mission_id, status=progress.status.value, progress=progress.snapshot())
        return self.view(mission_id) or {}

    def add_target(self, mission_id: int, target: Target) -> list[str]:
        """Add a target and its task chain to a flying mission; returns the new task ids."""
        realloc = self._reallocator(mission_id)
        total = len(self.flights[mission_id].progress.tasks) + len(target.tasks)
        if total > self.settings.max_tasks:
            raise SubmissionError(
                422, f"{total} tasks; a mission may hold at most {self.settings.max_tasks}",
                ["body", "tasks"],
            )  # fmt: skip
        self.check_target(target, ["body", "position"])
        ids = realloc.add_target(target)
        self._save(self.flights[mission_id].progress)
        return ids

    def cancel_task(self, mission_id: int, task_id: str) -> list[str]:
        """Cancel an open task of a flying mission (and the rest of its chain)."""
        chain = self._reallocator(mission_id).cancel_task(task_id)
        self._save(self.flights[mission_id].progress)
        return chain

    def _reallocator(self, mission_id: int) -> Reallocator:
        flight = self.flights.get(mission_id)
        if flight is None:
            row = self.store.mission(mission_id)
            if row is None:
                raise SubmissionError(404, f"no mission {mission_id}")
            raise SubmissionError(409, f"mission {mission_id} is {row.status}: its tasks are fixed")
        status = flight.progress.status
        realloc = flight.executor.realloc
        if status not in (MissionState.RUNNING, MissionState.PAUSED) or realloc is None:
            raise SubmissionError(409, f"mission {mission_id} is {status.value}: not flying yet")
        if flight.executor.aborting:
            raise SubmissionError(409, f"mission {mission_id} is being aborted")
        return realloc

    async def _control_stored(self, mission_id: int, action: str) -> dict[str, Any]:
        """A mission not in memory: finished, or interrupted by a previous run."""
        row = self.store.mission(mission_id)
        if row is None:
            raise SubmissionError(404, f"no mission {mission_id}")
        state = MissionState(row.status)
        if state is MissionState.INTERRUPTED and action == "abort":
            self._abort_interrupted(mission_id, row.plan, row.progress or {})
            await self.writer.flush()
            return self.view(mission_id) or {}
        if state is MissionState.INTERRUPTED and action == "resume":
            self._refuse_if_stopping()
            await self._resume_interrupted(mission_id)
            return self.view(mission_id) or {}
        raise SubmissionError(
            409, f"mission {mission_id} is {state.value}: it cannot be {ACTIONS[action]}"
        )

    def _abort_interrupted(
        self, mission_id: int, plan: dict[str, Any], snapshot: dict[str, Any]
    ) -> None:
        """Abort a mission a previous run left: LAND its vehicles that are still armed.

        The failsafe values the server set on them are written back too (LAND is not
        overridden by a ground-station failsafe, so this is safe while they land).
        """
        ids = [int(r["vehicle_id"]) for r in plan.get("routes", [])]
        up = [k for k in ids if (v := self.registry.vehicles.get(k)) is not None and v.armed]
        for k in up:
            task = asyncio.get_running_loop().create_task(self.commander.land(k))
            task.add_done_callback(_log_failure)
        self.writer.submit(self.store.add_event, mission_id, 0.0, "aborted", None, None,
                           f"landing {up}")  # fmt: skip
        self._write(mission_id, status=MissionState.ABORTED.value)
        saved = saved_from(snapshot)
        if self.failsafe is not None and saved:
            task = asyncio.get_running_loop().create_task(self._restore_stored(mission_id, saved))
            task.add_done_callback(_log_failure)

    async def _restore_stored(self, mission_id: int, saved: dict[int, Any]) -> None:
        assert self.failsafe is not None
        for sysid, values in sorted(saved.items()):
            try:
                detail = await self.failsafe.restore(sysid, values)
                kind = "failsafe_restored"
            except CommandError as exc:
                detail, kind = str(exc), "failsafe_not_restored"
            self.writer.submit(self.store.add_event, mission_id, 0.0, kind, sysid, None, detail)

    async def _resume_interrupted(self, mission_id: int) -> None:
        """Fly an interrupted mission on: its open tasks re-planned from where the vehicles are.

        Tasks done before the interruption (the stored snapshot, and every ``done``
        event, which is written as it happens) stay done. 409 when a vehicle is not
        connected or is held by another mission, or the mission had tasks added in
        flight (they are not in the stored submission).
        """
        row = self.store.mission(mission_id)
        assert row is not None
        snapshot = row.progress or {}
        mission = Mission.model_validate(row.submitted)
        plan = Plan.model_validate(row.plan)
        known = {s.id for s in mission.task_specs()}
        added = sorted(set(snapshot.get("tasks", {})) - known)
        if added:
            raise SubmissionError(
                409, f"mission {mission_id} had tasks added in flight ({', '.join(added[:5])}): "
                "it cannot be resumed; abort it and submit the rest",
            )  # fmt: skip
        ids = [r.vehicle_id for r in plan.routes]
        held = self.held_vehicles()
        taken = sorted(k for k in ids if k in held or k in self._reserved)
        if taken:
            raise SubmissionError(
                409, f"vehicles {taken} of mission {mission_id} are held by another mission"
            )
        alive = {v.system_id: v for v in self.registry.alive(self.settings.vehicle_timeout_s)}
        missing = [k for k in ids if k not in alive or alive[k].position is None]
        if missing:
            raise SubmissionError(
                409, f"mission {mission_id} cannot be resumed: vehicles {missing} are not "
                f"connected (connected: {sorted(alive) or 'none'})",
            )  # fmt: skip
        done = self._done_tasks(mission_id, snapshot)
        cancelled = {
            k for k, t in snapshot.get("tasks", {}).items() if t.get("status") == "cancelled"
        }
        planned = mission.with_positions(
            {k: p for k in ids if (p := alive[k].position) is not None}, override=True
        )
        progress = MissionProgress.from_plan(mission_id, planned, plan)
        progress.status = MissionState.INTERRUPTED
        progress.failsafe = saved_from(snapshot)
        for task in progress.tasks.values():
            old = snapshot.get("tasks", {}).get(task.task_id, {})
            if task.task_id in done:
                task.status, task.done_s = "done", old.get("done_s")
            elif task.task_id in cancelled:
                task.status = "cancelled"
            else:
                task.status, task.vehicle_id = "pending", None
        found = []
        for v in progress.vehicles.values():
            old = snapshot.get("vehicles", {}).get(str(v.vehicle_id), {})
            v.distance_m = float(old.get("distance_m") or 0.0)
            state = alive[v.vehicle_id]
            up = state.armed and state.position is not None and state.position[2] > AVOID_ALT_M
            if old.get("home") is not None:
                v.home = tuple(old["home"])  # type: ignore[assignment]
            v.route = [t for t in v.route if t in done]
            v.cursor = len(v.route)
            v.phase = "rejoin" if up else "preflight"
            found.append(f"{v.vehicle_id}: {'in the air' if up else 'on the ground'}")
        flight = Flight(planned, progress, self._executor(row.method, 0))
        self.flights[mission_id] = flight  # from here on, it is a live mission
        left = len(progress.tasks) - len(done) - len(cancelled)
        summary = f"{len(done)} tasks done before, {left} to fly; vehicles " + "; ".join(found)
        self.record_event(progress, "resuming", None, None, summary)
        flight.task = asyncio.get_running_loop().create_task(self._fly(flight, resume=True))

    def _done_tasks(self, mission_id: int, snapshot: dict[str, Any]) -> set[str]:
        """Tasks done before an interruption: by the stored snapshot and by the events."""
        done = {k for k, t in snapshot.get("tasks", {}).items() if t.get("status") == "done"}
        done |= {e.task_id for e in self.store.events(mission_id) if e.kind == "done" and e.task_id}
        return done

    async def survey_interrupted(self) -> dict[int, str]:
        """Record, per interrupted mission, what its vehicles are doing; commands nothing.

        Listens up to ``survey_wait_s`` for every vehicle of those missions to send a
        heartbeat and a position, then writes one ``found`` event per mission (armed,
        mode, position, or not heard). Returns mission id -> what was recorded.
        """
        missions = {}
        for mission_id in await asyncio.to_thread(self.store.interrupted):
            row = self.store.mission(mission_id)
            if row is not None:
                missions[mission_id] = [int(r["vehicle_id"]) for r in row.plan.get("routes", [])]
        wanted = {k for ids in missions.values() for k in ids}
        deadline = asyncio.get_running_loop().time() + self.settings.survey_wait_s
        while wanted and asyncio.get_running_loop().time() < deadline:
            if all(self._heard(k) for k in wanted):
                break
            await asyncio.sleep(0.1)
        found: dict[int, str] = {}
        if not missions:
            return found
        for mission_id, ids in missions.items():
            found[mission_id] = "; ".join(self._describe(k) for k in ids)
            self.writer.submit(
                self.store.add_event, mission_id, 0.0, "found", None, None, found[mission_id]
            )
            log.warning("interrupted mission %d: %s", mission_id, found[mission_id])
        await self.writer.flush()
        return found

    def _heard(self, sysid: int) -> bool:
        state = self.registry.vehicles.get(sysid)
        return state is not None and state.heartbeats > 0 and state.position is not None

    def _describe(self, sysid: int) -> str:
        state = self.registry.vehicles.get(sysid)
        if not self._heard(sysid) or state is None or state.position is None:
            return f"vehicle {sysid} not heard"
        x, y, z = (round(c, 1) + 0.0 for c in state.position)  # + 0.0: no "-0.0"
        armed = "armed" if state.armed else "disarmed"
        return f"vehicle {sysid} {armed} {state.mode} at ({x:.1f}, {y:.1f}, {z:.1f})"

    def record_event(
        self,
        progress: MissionProgress,
        kind: str,
        vehicle_id: int | None,
        task_id: str | None,
        detail: str,
    ) -> None:
        """Executor callback: queue the event and the mission's state for the writer.

        Progress snapshots are written on a timer (``snapshot_s``), not per event.
        """
        self.writer.submit(
            self.store.add_event, progress.mission_id, progress.time_s, kind, vehicle_id,
            task_id, detail,
        )  # fmt: skip
        self._write(progress.mission_id, status=progress.status.value)

    def view(self, mission_id: int) -> dict[str, Any] | None:
        """A mission as the API serves it: stored record, with live progress if flying."""
        row = self.store.mission(mission_id)
        if row is None:
            return None
        live = self.live.get(mission_id)
        progress = live.snapshot() if live is not None else row.progress
        status = live.status.value if live is not None else row.status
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
        """Start the shutdown (idempotent): refuse new missions, stop those in flight, land.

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
        """Cancel planning and the flights first (nothing arms or takes off after), then land.

        Missions cut short are stored as interrupted, with the vehicles' phases after
        landing (or holding, by ``shutdown_action``). A vehicle still armed from a
        finished mission (say, one that failed in the air) is told to land too.
        """
        await asyncio.to_thread(self.planner.close)  # a plan in hand answers 503 at once
        flights = list(self.flights.values())
        await cancel_and_wait([f.task for f in flights if f.task is not None])
        covered = {k for f in flights for k in f.progress.vehicles}
        strays = [k for k in sorted(self._flown - covered) if self._armed(k)]
        if self.settings.shutdown_action == "hold":
            await asyncio.gather(*(f.executor.hold_all(f.progress) for f in flights))
        else:
            wait_s = self.settings.shutdown_wait_s
            strays_down = asyncio.gather(
                *(self.commander.land(k) for k in strays), return_exceptions=True
            )
            results = await asyncio.gather(
                *(f.executor.land_all(f.progress, wait_s) for f in flights)
            )
            await strays_down
            still_up = sorted(k for r in results for k in r)
            if still_up:
                log.warning("vehicles %s still armed after %.0f s", still_up, wait_s)
        await asyncio.gather(*(f.executor.restore_failsafe(f.progress) for f in flights))
        for f in flights:
            self._save(f.progress)
        if self._snapshots is not None:
            self._snapshots.cancel()
        await self.writer.flush()

    def _armed(self, sysid: int) -> bool:
        state = self.registry.vehicles.get(sysid)
        return state is not None and state.armed


def _log_failure(task: asyncio.Task[None]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.warning("%s", task.exception())
