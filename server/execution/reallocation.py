"""Routes that change in flight: re-planning after a loss, tasks added and cancelled.

One re-plan runs at a time; a request that arrives while one runs makes another
follow it, so every change is planned with what was true when it started. The
allocator runs in the planning pool under a short budget (``replan_time_limit_s``);
while it plans, every vehicle goes on with its route. The new plan is put back
against the routes as they are by then: a task a vehicle has started meanwhile
stays with it.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable

from missions.model import Mission, Position, Target
from missions.plan import Plan
from server.errors import SubmissionError
from server.execution.progress import MissionProgress, TaskProgress, VehicleProgress
from server.execution.replan import IN_PROGRESS, OPEN, build, routes

log = logging.getLogger(__name__)

CANDIDATES = frozenset({"preflight", "rejoin", "takeoff", "flying", "returning"})
"""Vehicle phases that can take new tasks (a returning vehicle turns back)."""

Planner = Callable[[Mission], Awaitable[Plan]]
EventFn = Callable[[str, int | None, str | None, str], None]


class Reallocator:
    """Re-plans a flying mission's open tasks with its allocator."""

    def __init__(
        self,
        progress: MissionProgress,
        planner: Planner,
        positions: Callable[[int], Position | None],
        event: EventFn,
        restart: Callable[[VehicleProgress], None],
    ) -> None:
        self.progress = progress
        self.planner = planner
        self.positions = positions
        self.event = event
        self.restart = restart
        """Called for a vehicle whose current task changed (steer anew, or go home)."""
        self.mission: Mission | None = None
        self._task: asyncio.Task[None] | None = None
        self._again = False

    @property
    def busy(self) -> bool:
        return self._task is not None and not self._task.done()

    def request(self, why: str) -> None:
        """Re-plan now, or right after the re-plan under way."""
        if self.busy:
            self._again = True
            return
        self._task = asyncio.get_running_loop().create_task(self._run(why))

    async def replan_now(self, why: str) -> None:
        """Re-plan the open tasks and wait for it (a resumed mission, before it flies)."""
        await self._replan(why)

    def cancel(self) -> None:
        if self._task is not None:
            self._task.cancel()

    def release(self, v: VehicleProgress) -> None:
        """``v`` will do nothing more: its open tasks lose their vehicle."""
        for task_id in v.route[v.cursor :]:
            task = self.progress.tasks[task_id]
            if task.status not in ("done", "cancelled"):
                task.status, task.vehicle_id = "pending", None
                task.reached_s = None
        v.route = v.route[: v.cursor]

    def add_target(self, target: Target) -> list[str]:
        """Add ``target`` and its chain (422 if invalid or undoable); returns the task ids."""
        assert self.mission is not None
        if any(t.id == target.id for t in self.mission.targets):
            raise SubmissionError(422, f"target {target.id!r} exists", ["body", "id"])
        data = self.mission.model_dump()
        data["targets"].append(target.model_dump())
        try:
            mission = Mission.model_validate(data)
        except ValueError as exc:
            raise SubmissionError(422, str(exc), ["body"]) from None
        specs = [s for s in mission.task_specs() if s.target_id == target.id]
        by_id = {s.index: s.id for s in mission.task_specs()}
        for s in specs:
            self.progress.tasks[s.id] = TaskProgress(
                task_id=s.id, target_id=s.target_id, kind=s.task.kind, vehicle_id=None,
                position=s.position, service_s=mission.service_s(s.task),
                predecessor=by_id[s.predecessor] if s.predecessor is not None else None,
            )  # fmt: skip
        self.mission = mission
        ids = [s.id for s in specs]
        self.event("tasks_added", None, None, ", ".join(ids))
        self.request(f"{len(ids)} tasks added")
        return ids

    def cancel_task(self, task_id: str) -> list[str]:
        """Cancel an open task and the rest of its chain; 404 / 409 otherwise."""
        task = self.progress.tasks.get(task_id)
        if task is None:
            raise SubmissionError(404, f"no task {task_id!r} in this mission")
        if task.status not in OPEN and task.status != "unassigned":
            raise SubmissionError(409, f"task {task_id!r} is {task.status}: it cannot be cancelled")
        chain = [task_id, *self._successors(task_id)]
        for k in chain:
            self.progress.tasks[k].status = "cancelled"
        for v in self.progress.vehicles.values():
            current = v.current_task
            v.route = v.route[: v.cursor] + [t for t in v.route[v.cursor :] if t not in chain]
            if v.current_task != current:
                self.restart(v)
        self.event("tasks_cancelled", None, task_id, ", ".join(chain))
        self.request(f"{len(chain)} tasks cancelled")
        return chain

    def _successors(self, task_id: str) -> list[str]:
        out: list[str] = []
        frontier = task_id
        while True:
            nxt = [t.task_id for t in self.progress.tasks.values() if t.predecessor == frontier]
            if not nxt or self.progress.tasks[nxt[0]].status in ("done", "cancelled"):
                return out
            out.append(nxt[0])
            frontier = nxt[0]

    async def _run(self, why: str) -> None:
        while True:
            self._again = False
            try:
                await self._replan(why)
            except asyncio.CancelledError:
                raise
            except Exception:
                log.exception("mission %d: re-plan failed", self.progress.mission_id)
            if not self._again:
                return
            why = "changes while re-planning"

    async def _replan(self, why: str) -> None:
        assert self.mission is not None
        progress = self.progress
        vehicles = [v for v in progress.vehicles.values() if v.phase in CANDIDATES]
        starts: dict[int, Position] = {}
        kept: set[str] = set()
        for v in vehicles:
            current = v.current_task
            if current is not None and progress.tasks[current].status in IN_PROGRESS:
                kept.add(current)
                starts[v.vehicle_id] = progress.tasks[current].position
            else:
                starts[v.vehicle_id] = self.positions(v.vehicle_id) or v.home
        open_tasks = [
            t.task_id for t in progress.tasks.values() if t.status in OPEN and t.task_id not in kept
        ]
        if not open_tasks:
            return
        sub = build(self.mission, progress, open_tasks, starts)
        for task_id in sub.undoable:
            progress.tasks[task_id].status = "unassigned"
            progress.tasks[task_id].vehicle_id = None
            self.event("task_undoable", None, task_id, "no remaining vehicle can do it")
        if not sub.ids:
            self._apply({})
            return
        self.event("replanning", None, None, f"{why}: {len(sub.ids)} open tasks")
        plan = await self.planner(sub.mission)
        new, left = routes(plan, sub)
        for task_id in left:
            progress.tasks[task_id].status = "unassigned"
            progress.tasks[task_id].vehicle_id = None
            self.event("task_undoable", None, task_id, plan.undone.get(task_id, "not planned"))
        self._apply(new)
        self.event("replanned", None, None, _describe(new))

    def _apply(self, new: dict[int, list[str]]) -> None:
        """Put ``new`` routes in place against the routes as they are now."""
        progress = self.progress
        busy = {}
        for v in progress.vehicles.values():
            current = v.current_task
            if current is not None and progress.tasks[current].status in IN_PROGRESS:
                busy[current] = v.vehicle_id
        orphans = False
        for k, route in new.items():
            new[k] = [t for t in route if busy.get(t, k) == k and progress.tasks[t].status in OPEN]
        for v in progress.vehicles.values():
            current = v.current_task
            if v.phase not in CANDIDATES:
                orphans |= bool(new.get(v.vehicle_id))
                continue
            keep = [current] if current in busy else []
            rest = [t for t in new.get(v.vehicle_id, []) if t not in keep]
            v.route = v.route[: v.cursor] + keep + rest
            for task_id in rest:
                progress.tasks[task_id].vehicle_id = v.vehicle_id
            if v.current_task != current or (v.phase == "returning" and rest):
                self.restart(v)
        if orphans:
            self.request("a vehicle was lost while re-planning")


def _describe(new: dict[int, list[str]]) -> str:
    return "; ".join(f"vehicle {k}: {len(r)} tasks" for k, r in sorted(new.items()) if r)
