"""The mission executor: arm, take off, fly each vehicle's plan, land.

Control ticks are driven by telemetry: a tick runs whenever the fleet's
vehicle clock has advanced by ``1 / control_hz`` since the previous one, so the
same mission gives the same timings at any simulator speed-up. On each tick
the controller is evaluated once for all flying vehicles and one velocity
setpoint per vehicle is streamed. A task is done when its vehicle has held
inside ``radius_m`` for the mission's hold time plus the task's duration,
measured on the vehicle's clock, after the task's chain predecessor is done.

Vehicles share targets (a strike follows a reconnaissance at the same place),
so a vehicle whose task is blocked -- its predecessor is not done, or another
vehicle is at the target -- waits at a stand-off point ``STANDOFF_M`` outside
the radius on its line of approach. A vehicle whose route is finished flies
back over its start point at take-off altitude and lands there, so vehicles
never land on each other at a shared target.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable, Coroutine, Iterable
from typing import Any

import numpy as np

from missions.model import Mission
from missions.plan import Plan
from policies.base import Controller, FleetObservation
from server.execution.failsafe import FailsafeGuard
from server.execution.lifecycle import MissionState, check
from server.execution.progress import (
    TERMINAL_PHASES,
    MissionProgress,
    TaskProgress,
    TickTimes,
    VehicleProgress,
)
from server.execution.reallocation import Planner, Reallocator
from server.execution.safety import VehicleLimits, make_safety_filter, read_limits
from server.execution.separation import SeparationMonitor
from server.mavlink.commands import Commander, CommandError
from server.mavlink.params import ParamClient
from server.mavlink.vehicles import VehicleRegistry
from server.settings import Settings

log = logging.getLogger(__name__)

STANDOFF_M = 4.0
"""How far outside the task radius a blocked vehicle waits [m]."""
OCCUPIED_MARGIN_M = 1.0
"""Another vehicle this close outside the radius still occupies the target [m]."""
AIRBORNE = frozenset({"takeoff", "flying", "returning", "landing"})
AVOID_ALT_M = 0.5
"""Armed vehicles above this altitude are obstacles for the controller [m]."""
SAME_TIME_S = 0.15
"""Telemetry older than this behind the fleet's newest is not used to judge separation [s]."""
FOLLOW_PERIOD_S = 1.5
"""How often the failsafe timeouts are checked against the vehicles' clock rates [s, wall]."""
FOLLOW_STOP_S = 5.0
"""How long a release waits for a timeout rewrite under way before cancelling it [s, wall]."""

EventSink = Callable[[MissionProgress, str, int | None, str | None, str], None]


class Executor:
    """Flies one mission over MAVLink; the service may pause, resume or abort it meanwhile.

    Pause holds the mission's airborne vehicles where they are (LOITER; a vehicle
    still taking off finishes its climb first); resume hands them back to GUIDED.
    Abort cancels every unfinished task and flies each vehicle home to land, as a
    finished route does; a vehicle not yet airborne stays on the ground.
    """

    def __init__(
        self,
        settings: Settings,
        registry: VehicleRegistry,
        commander: Commander,
        controller: Controller,
        on_event: EventSink,
        planner: Planner | None = None,
        failsafe: FailsafeGuard | None = None,
        params: ParamClient | None = None,
    ) -> None:
        self.settings = settings
        self.failsafe = failsafe
        """Arms each vehicle's ground-station failsafe before it flies (None: left alone)."""
        self.planner = planner
        """Plans a sub-mission with the mission's allocator (re-allocation in flight)."""
        self.realloc: Reallocator | None = None
        self._hb_mark: dict[int, float] = {}
        """Per vehicle, the heartbeat count when the server last put it in GUIDED, armed:
        only a later heartbeat says what the vehicle's mode and arming are since."""
        self.registry = registry
        self.commander = commander
        self.controller = controller
        self.on_event = on_event
        self._pending: set[asyncio.Task[None]] = set()
        self._preflights: dict[int, asyncio.Task[None]] = {}
        self._held: set[int] = set()
        self.paused = False
        self.aborting = False
        self._mission: Mission | None = None
        self._paused_s = 0.0
        """Vehicle time spent paused, not counted against the mission timeout [s]."""
        self.params = params
        """Reads each vehicle's acceleration and speed limits before it flies (None: defaults)."""
        self._limits: dict[int, VehicleLimits] = {}
        self._late_s = 0.0
        """How much longer than one control period the last tick came after the one before
        [s, vehicle time]: a set-point may be held that much longer, and the filter knows."""
        self.safety = make_safety_filter(settings) if settings.safety_filter else None
        """Every set-point passes it before it is sent (None: off, for evaluation only)."""
        self._follow_stop = asyncio.Event()
        self._follower: asyncio.Task[None] | None = None
        """Keeps the failsafe timeouts in step with the vehicles' clocks while flying."""

    async def fly(self, mission: Mission, progress: MissionProgress, resume: bool = False) -> None:
        """Fly ``mission`` to the end (completed, aborted, failed or timed out).

        ``resume``: an interrupted mission, whose open tasks are re-planned first from
        the vehicles' live positions; its airborne vehicles are in phase ``rejoin``.
        """
        wall0 = time.monotonic()
        self._mission = mission
        self.realloc = self._reallocator(mission, progress)
        progress.controller = self.controller.name
        progress.safety_filter = self.safety
        progress.separation = SeparationMonitor(self.settings.near_miss_m)
        self.controller.reset()
        if self.safety is not None:
            self.safety.reset()
        progress.ticks = TickTimes(self.settings.tick_window)
        self._set_state(progress, MissionState.RUNNING, f"{len(progress.vehicles)} vehicles")
        if resume:
            await self.realloc.replan_now("resumed")
            for v in progress.vehicles.values():
                if v.phase == "preflight" and v.current_task is None:
                    v.phase = "idle"
        for v in progress.vehicles.values():
            if v.phase == "preflight":
                self._preflights[v.vehicle_id] = self._spawn(self._preflight(mission, progress, v))
            elif v.phase == "rejoin":
                self._preflights[v.vehicle_id] = self._spawn(self._rejoin(mission, progress, v))
        if self.failsafe is not None:
            self._follower = asyncio.get_running_loop().create_task(self._follow_clocks(progress))
        wake = self.registry.position_event()
        last_tick = last_now = -math.inf
        try:
            while not progress.finished():
                await self._wait_telemetry(wake)
                progress.wall_s = time.monotonic() - wall0
                now = self._fleet_time(progress)
                self._track(progress)
                self._check_lost(progress)
                if progress.start_s is None:
                    progress.start_s = now
                    log.info("mission %d starts at vehicle time %.2f s", progress.mission_id, now)
                progress.time_s = now - progress.start_s
                if self.paused:
                    self._paused_s += max(0.0, now - last_now) if last_now > -math.inf else 0.0
                last_now = now
                if progress.time_s - self._paused_s > self.settings.mission_timeout_s:
                    self._fail_remaining(progress, "mission timed out")
                    break
                if now - last_tick >= 1.0 / self.settings.control_hz - 1e-6:
                    if last_tick > -math.inf:
                        self._late_s = max(0.0, now - last_tick - 1.0 / self.settings.control_hz)
                    last_tick = now
                    started = time.perf_counter()
                    self._tick(mission, progress)
                    progress.ticks.add(time.perf_counter() - started)
        finally:
            self.registry.drop_position_event(wake)
            self._follow_stop.set()
            self.realloc.cancel()
            for task in list(self._pending):
                task.cancel()
            progress.wall_s = time.monotonic() - wall0
        await self.restore_failsafe(progress)
        self._finish(progress)

    def _reallocator(self, mission: Mission, progress: MissionProgress) -> Reallocator:
        async def plan(sub: Mission) -> Plan:
            if self.planner is None:
                raise RuntimeError("no planner to re-allocate with")
            return await self.planner(sub)

        def event(kind: str, vehicle: int | None, task: str | None, detail: str) -> None:
            self._event(progress, kind, vehicle, task, detail)

        realloc = Reallocator(
            progress, plan, self._position, event, lambda v: self._restart(progress, v)
        )
        realloc.mission = mission
        return realloc

    def _position(self, sysid: int) -> tuple[float, float, float] | None:
        state = self.registry.vehicles.get(sysid)
        return state.position if state is not None else None

    def _restart(self, progress: MissionProgress, v: VehicleProgress) -> None:
        """``v``'s current task changed under it (a re-plan, a cancel): steer anew."""
        v.aim, v.hold_since_s = None, None
        if v.phase in ("flying", "returning") and self._mission is not None:
            v.phase = "flying"
            self._start_task(self._mission, progress, v)

    def _finish(self, progress: MissionProgress) -> None:
        ok = all(t.status in ("done", "cancelled") for t in progress.tasks.values())
        if self.aborting:
            final = MissionState.ABORTED
        else:
            final = MissionState.COMPLETED if ok else MissionState.FAILED
        self._set_state(
            progress, final, f"{progress.done}/{len(progress.tasks)} tasks done", force=True
        )

    # --- pause, resume, abort (called by the service on the event loop) -----------------

    def pause(self, progress: MissionProgress) -> None:
        """Hold every airborne vehicle of the mission where it is (see the class docstring)."""
        self._set_state(progress, MissionState.PAUSED)
        self.paused = True
        for v in progress.vehicles.values():
            if v.phase in ("flying", "returning"):
                self._hold(progress, v)

    def resume(self, progress: MissionProgress) -> None:
        """Hand the held vehicles back to GUIDED and go on where the mission was."""
        self._set_state(progress, MissionState.RUNNING)
        self._release(progress)

    def abort(self, progress: MissionProgress) -> None:
        """Cancel every unfinished task; fly each airborne vehicle home and land it."""
        check(progress.status, MissionState.ABORTED)
        self.aborting = True
        self._event(progress, "aborting", None, None, "vehicles return to their start points")
        if self.paused:
            self._release(progress)
        for task in progress.tasks.values():
            if task.status not in ("done", "failed", "unassigned", "cancelled"):
                task.status = "cancelled"
        for v in progress.vehicles.values():
            v.cursor = len(v.route)
            if v.phase == "preflight":
                self._ground(progress, v)
            elif v.phase == "flying" and self._mission is not None:
                self._start_task(self._mission, progress, v)

    def _ground(self, progress: MissionProgress, v: VehicleProgress) -> None:
        """Abort before take-off: stop the preflight; land (disarm) what was armed."""
        task = self._preflights.pop(v.vehicle_id, None)
        if task is not None:
            task.cancel()
        if self._armed(v.vehicle_id):
            v.phase = "landing"
            self._spawn(self._land(progress, v))
        else:
            v.phase = "idle"

    def _hold(self, progress: MissionProgress, v: VehicleProgress) -> None:
        if v.vehicle_id not in self._held:
            self._held.add(v.vehicle_id)
            self._spawn(self._mode(progress, v, "LOITER"))

    def _release(self, progress: MissionProgress) -> None:
        self.paused = False
        for k in sorted(self._held):
            v = progress.vehicles[k]
            v.hold_since_s = None  # a hold at a task starts over
            self._hb_mark[k] = math.inf  # until the vehicle confirms GUIDED
            self._spawn(self._mode(progress, v, "GUIDED"))
        self._held.clear()

    async def _mode(self, progress: MissionProgress, v: VehicleProgress, mode: str) -> None:
        try:
            await self.commander.set_mode(v.vehicle_id, mode)
        except CommandError as exc:
            self._event(progress, "command_failed", v.vehicle_id, None, str(exc))
            return
        if mode == "GUIDED":
            self._mark(v.vehicle_id)

    def _mark(self, sysid: int) -> None:
        state = self.registry.vehicles.get(sysid)
        self._hb_mark[sysid] = state.heartbeats if state is not None else math.inf

    def _set_state(
        self, progress: MissionProgress, state: MissionState, detail: str = "", force: bool = False
    ) -> None:
        """Change the mission's state (legal changes only, unless ``force``) and record it."""
        if not force:
            check(progress.status, state)
        progress.status = state
        self._event(progress, state.value, None, None, detail)

    # --- lifecycle of one vehicle -------------------------------------------------------

    async def _preflight(
        self, mission: Mission, progress: MissionProgress, v: VehicleProgress
    ) -> None:
        sysid = v.vehicle_id
        # ArduPilot takes off in GUIDED; PX4 from Hold (AUTO.TAKEOFF), OFFBOARD comes after
        if not await self._take_control(progress, v, self.commander.adapter(sysid).takeoff_role):
            return
        try:
            await self.commander.arm(sysid)
            await self.commander.takeoff(sysid, mission.takeoff_alt_m)
        except CommandError as exc:
            self._vehicle_failed(progress, v, str(exc))
            return
        self._controlled(progress, v, "takeoff", f"to {mission.takeoff_alt_m:.1f} m")

    async def _rejoin(
        self, mission: Mission, progress: MissionProgress, v: VehicleProgress
    ) -> None:
        """A resumed mission's vehicle still in the air: take it back in GUIDED, fly on."""
        if not await self._take_control(progress, v):
            return
        self._controlled(progress, v, "flying", "in the air, GUIDED", kind="rejoined")
        self._start_task(mission, progress, v)

    async def _take_control(
        self, progress: MissionProgress, v: VehicleProgress, role: str = "GUIDED"
    ) -> bool:
        """Failsafe, telemetry rate and GUIDED (or ``role``), which every vehicle needs before
        it is flown; False (and the vehicle failed) when one of them is refused."""
        sysid = v.vehicle_id
        try:
            await self._arm_failsafe(progress, sysid)
            await self._read_limits(progress, sysid)
            await self.commander.set_rate(sysid, 32, self.settings.telemetry_hz)
            await self.commander.set_mode(sysid, role)
        except CommandError as exc:
            self._vehicle_failed(progress, v, str(exc))
            return False
        return True

    def _controlled(
        self, progress: MissionProgress, v: VehicleProgress, phase: str, detail: str,
        kind: str | None = None,
    ) -> None:  # fmt: skip
        """The vehicle is the server's to fly from now on: record it in ``phase``."""
        sysid = v.vehicle_id
        self._preflights.pop(sysid, None)
        self._mark(sysid)
        v.phase = phase
        v.takeoff_s = self.registry.vehicles[sysid].time_s
        self._event(progress, kind or phase, sysid, None, detail)

    async def _read_limits(self, progress: MissionProgress, sysid: int) -> None:
        """The vehicle's acceleration and speed limits, for the safety filter's braking.

        A vehicle that does not answer keeps the filter's defaults, and the event says so:
        its limits are an assumption of the filter's guarantee, not a reason not to fly.
        """
        if self.params is None or self.safety is None:
            return
        try:
            limits = await read_limits(self.params, sysid, self.commander.adapter(sysid).limits)
        except CommandError as exc:
            self._event(progress, "limits_unknown", sysid, None,
                        f"{exc}; the safety filter assumes "
                        f"{self.safety.config.accel_mps2:g} m/s^2")
            return
        self._limits[sysid] = limits
        self._event(progress, "limits", sysid, None, limits.describe())

    async def _arm_failsafe(self, progress: MissionProgress, sysid: int) -> None:
        """Set the vehicle's ground-station failsafe, keeping its own values to restore."""
        if self.failsafe is None:
            return
        saved, detail = await self.failsafe.arm(sysid, progress.failsafe.get(sysid))
        progress.failsafe[sysid] = saved
        self._event(progress, "failsafe_set", sysid, None, detail)

    async def _follow_clocks(self, progress: MissionProgress) -> None:
        """Every ``FOLLOW_PERIOD_S``, rewrite the FS_GCS_TIMEOUT of each vehicle flown whose
        clock rate moved past it (off the control tick; each write a bounded wait)."""
        guard = self.failsafe
        assert guard is not None
        while not self._follow_stop.is_set():
            try:
                await asyncio.wait_for(self._follow_stop.wait(), FOLLOW_PERIOD_S)
                return
            except TimeoutError:
                pass
            ids = [
                k for k, v in sorted(progress.vehicles.items())
                if k in progress.failsafe and k in guard.written and v.phase not in TERMINAL_PHASES
            ]  # fmt: skip
            found = await asyncio.gather(
                *(guard.follow(k, progress.failsafe[k]) for k in ids), return_exceptions=True
            )
            for sysid, events in zip(ids, found, strict=True):
                if isinstance(events, CommandError):
                    self._event(progress, "failsafe_not_updated", sysid, None, str(events))
                elif isinstance(events, BaseException):
                    raise events
                else:
                    for kind, detail in events:
                        self._event(progress, kind, sysid, None, detail)

    async def _stop_following(self) -> None:
        """Let a timeout rewrite under way finish (bounded), so that no echo of it meets the
        restore's; then the follower is gone."""
        task, self._follower = self._follower, None
        if task is None:
            return
        self._follow_stop.set()
        await asyncio.wait({task}, timeout=FOLLOW_STOP_S)
        await cancel_and_wait([task])
        if not task.cancelled() and task.exception() is not None:
            log.error("failsafe follower failed", exc_info=task.exception())

    async def restore_failsafe(self, progress: MissionProgress) -> None:
        """Release: write back each vehicle's own failsafe values (bounded; silent ones skipped)."""
        await self._stop_following()
        if self.failsafe is None or not progress.failsafe:
            return
        guard = self.failsafe
        alive = {s.system_id for s in self.registry.alive(self.settings.vehicle_timeout_s)}

        async def one(sysid: int) -> None:
            if sysid not in alive:
                self._event(progress, "failsafe_not_restored", sysid, None, "vehicle not heard")
                return
            try:
                detail = await guard.restore(sysid, progress.failsafe[sysid])
            except CommandError as exc:
                self._event(progress, "failsafe_not_restored", sysid, None, str(exc))
                return
            progress.failsafe.pop(sysid, None)
            self._event(progress, "failsafe_restored", sysid, None, detail)

        await asyncio.gather(*(one(k) for k in sorted(progress.failsafe)))

    async def _land(self, progress: MissionProgress, v: VehicleProgress) -> None:
        try:
            await self.commander.land(v.vehicle_id)
        except CommandError as exc:
            self._vehicle_failed(progress, v, str(exc))

    async def land_all(self, progress: MissionProgress, timeout_s: float) -> list[int]:
        """Shutdown: LAND every vehicle of the mission that is or may become armed; bounded wait.

        Meant to run after :meth:`fly` was cancelled, so nothing arms or takes off any more.
        LAND goes to vehicles still in preflight too: an arm or take-off already on its
        way is undone (in LAND a vehicle on the ground disarms, and none arms). Waits until
        each reports LAND and disarmed, or ``timeout_s`` [s wall] has passed; returns the
        vehicles still armed then.
        """
        await cancel_and_wait(self._pending)  # preflight: no mode change, arm or take-off after
        pending = {
            v.vehicle_id: v
            for v in progress.vehicles.values()
            if v.phase not in ("landed", "idle", "lost")
            or (v.phase != "lost" and self._armed(v.vehicle_id))
        }
        if not pending:
            return []
        log.info("mission %d: landing vehicles %s", progress.mission_id, sorted(pending))
        sends = {k: asyncio.ensure_future(self.commander.land(k)) for k in pending}
        deadline = time.monotonic() + timeout_s
        try:
            while pending and time.monotonic() < deadline:
                await asyncio.sleep(0.1)
                for k in list(pending):
                    if self._landed(k):
                        self._mark_landed(progress, pending.pop(k))
                    elif sends[k].done() and sends[k].exception() is not None:
                        log.warning("%s", sends[k].exception())  # refused or unreachable
                        pending.pop(k)
        finally:
            for send in sends.values():
                send.cancel()
            await asyncio.gather(*sends.values(), return_exceptions=True)
        return sorted(k for k in sends if self._armed(k))

    async def hold_all(self, progress: MissionProgress, timeout_s: float = 5.0) -> list[int]:
        """Shutdown by setting: every airborne vehicle of the mission holds where it is (LOITER).

        Like :meth:`land_all`, meant after :meth:`fly` was cancelled. Returns the vehicles
        that did not confirm within ``timeout_s`` [s wall].
        """
        await cancel_and_wait(self._pending)
        up = sorted(
            v.vehicle_id
            for v in progress.vehicles.values()
            if v.phase in AIRBORNE or self._armed(v.vehicle_id)
        )
        sends = [asyncio.ensure_future(self.commander.set_mode(k, "LOITER")) for k in up]
        done, pending = await asyncio.wait(sends, timeout=timeout_s) if sends else (set(), set())
        for send in pending:
            send.cancel()
        failed = sorted(k for k, send in zip(up, sends, strict=True) if send in pending
                        or send.exception() is not None)  # fmt: skip
        held = [k for k in up if k not in failed]
        if held:
            self._event(progress, "held", None, None, f"vehicles {held} hold (LOITER)")
        return failed

    def _mark_landed(self, progress: MissionProgress, v: VehicleProgress) -> None:
        if v.phase in AIRBORNE:
            v.phase, v.landed_s = "landed", self.registry.vehicles[v.vehicle_id].time_s
            self._event(progress, "landed", v.vehicle_id, None, "disarmed (shutdown)")

    def _armed(self, sysid: int) -> bool:
        state = self.registry.vehicles.get(sysid)
        return state is not None and state.armed

    def _landed(self, sysid: int) -> bool:
        """Disarmed in LAND: heard after our LAND command, so no arm is still on its way."""
        state = self.registry.vehicles.get(sysid)
        return state is not None and state.mode == "LAND" and not state.armed

    # --- the control tick ---------------------------------------------------------------

    def _tick(self, mission: Mission, progress: MissionProgress) -> None:
        if self.paused:
            self._tick_paused(mission, progress)
            return
        for v in progress.vehicles.values():
            self._advance_phase(mission, progress, v)
        flying = [v for v in progress.vehicles.values() if v.phase in ("flying", "returning")]
        if not flying:
            return
        states = [self.registry.vehicles[v.vehicle_id] for v in flying]
        obs = self._observation(progress, flying, states)
        commands = self.controller.setpoints(obs)
        if self.safety is not None:
            commands = self.safety.filter(obs, commands)
        for v, state, cmd in zip(flying, states, commands, strict=True):
            self.commander.velocity(
                v.vehicle_id, state.time_s, (float(cmd[0]), float(cmd[1]), float(cmd[2]))
            )

    def _tick_paused(self, mission: Mission, progress: MissionProgress) -> None:
        """Paused: no setpoints; a climb that ends is held; a landing goes on to the ground."""
        for v in progress.vehicles.values():
            state = self.registry.vehicles.get(v.vehicle_id)
            if state is None or state.position is None:
                continue
            if v.phase == "takeoff" and state.position[2] >= 0.9 * mission.takeoff_alt_m:
                v.phase = "flying"
                self._start_task(mission, progress, v)
                self._hold(progress, v)
            elif v.phase == "landing" and not state.armed:
                v.phase, v.landed_s = "landed", state.time_s
                self._event(progress, "landed", v.vehicle_id, None, "disarmed")

    def _observation(
        self, progress: MissionProgress, flying: list[VehicleProgress], states: list[Any]
    ) -> FleetObservation:
        """The controller's view: the flying vehicles, and every other airborne one to avoid."""
        controlled = {v.vehicle_id for v in flying}
        others = [
            s
            for k, s in sorted(self.registry.vehicles.items())
            if k not in controlled
            and s.position is not None
            and s.armed
            and s.position[2] >= AVOID_ALT_M
        ]
        unstarted = sum(t.status in ("pending", "waiting") for t in progress.tasks.values())
        now, wall = self._fleet_time(progress), time.monotonic()
        limits = [self._limits.get(v.vehicle_id) for v in flying]
        speeds = [v.cruise_speed_mps if lim is None else min(v.cruise_speed_mps, lim.speed_mps)
                  for v, lim in zip(flying, limits, strict=True)]
        return FleetObservation(
            positions=np.array([s.position for s in states]),
            velocities=np.array([s.velocity for s in states]),
            targets=np.array([self._target(progress, v) for v in flying]),
            max_speed_mps=np.array(speeds),
            max_accel_mps2=np.array([np.nan if lim is None else lim.accel_mps2
                                     for lim in limits]),
            telemetry_age_s=np.array([telemetry_age(s, now, wall) + self._late_s
                                      for s in states]),
            vehicle_ids=np.array([v.vehicle_id for v in flying]),
            has_target=np.ones(len(flying), dtype=bool),
            attitudes=np.array([s.attitude for s in states]),
            body_rates=np.array([s.body_rates for s in states]),
            available=np.full(len(flying), unstarted),
            completed=np.array(
                [sum(progress.tasks[t].status == "done" for t in v.route) for v in flying]
            ),
            obstacle_positions=np.array([s.position for s in others]).reshape(-1, 3),
            obstacle_velocities=np.array([s.velocity for s in others]).reshape(-1, 3),
        )

    def _advance_phase(
        self, mission: Mission, progress: MissionProgress, v: VehicleProgress
    ) -> None:
        state = self.registry.vehicles.get(v.vehicle_id)
        if state is None or state.position is None:
            return
        if v.phase == "takeoff" and state.position[2] >= 0.9 * mission.takeoff_alt_m:
            v.phase = "flying"
            if state.mode != "GUIDED":  # took off in another mode (PX4: AUTO.TAKEOFF)
                self._hb_mark[v.vehicle_id] = math.inf  # until the vehicle confirms GUIDED
                self._spawn(self._mode(progress, v, "GUIDED"))
            self._start_task(mission, progress, v)
        elif v.phase == "flying":
            self._update_task(mission, progress, v, state.position, state.time_s)
        elif (
            v.phase == "returning"
            and v.aim is not None
            and math.dist(state.position[:2], v.aim[:2]) <= mission.radius_m
        ):
            v.phase = "landing"
            self._event(progress, "landing", v.vehicle_id, None, "over start point")
            self._spawn(self._land(progress, v))
        elif v.phase == "landing" and not state.armed:
            v.phase = "landed"
            v.landed_s = state.time_s
            self._event(progress, "landed", v.vehicle_id, None, "disarmed")

    def _target(self, progress: MissionProgress, v: VehicleProgress) -> tuple[float, float, float]:
        if v.aim is not None:
            return v.aim
        return progress.tasks[v.current_task].position  # type: ignore[index]

    def _start_task(self, mission: Mission, progress: MissionProgress, v: VehicleProgress) -> None:
        task_id = v.current_task
        v.hold_since_s = None
        v.aim = None
        if task_id is None:
            v.phase = "returning"
            v.aim = (v.home[0], v.home[1], mission.takeoff_alt_m)
            self._event(progress, "returning", v.vehicle_id, None, "route finished")
            return
        progress.tasks[task_id].status = "active"

    def _update_task(
        self,
        mission: Mission,
        progress: MissionProgress,
        v: VehicleProgress,
        position: tuple[float, float, float],
        now: float,
    ) -> None:
        task = progress.tasks[v.current_task]  # type: ignore[index]
        if self._blocked(mission, progress, v, task):
            task.status = "waiting"
            v.hold_since_s = None
            if v.aim is None:
                v.aim = _standoff(position, task.position, mission.radius_m + STANDOFF_M)
            return
        v.aim = None
        task.status = "active"
        if math.dist(position, task.position) > mission.radius_m:
            v.hold_since_s = None
            return
        if task.reached_s is None:
            task.reached_s = now
            self._event(progress, "reached", v.vehicle_id, task.task_id, "")
        task.status = "holding"
        if v.hold_since_s is None:
            v.hold_since_s = now
        if now - v.hold_since_s >= task.service_s - 1e-6:
            task.status = "done"
            task.done_s = now
            self._event(
                progress, "done", v.vehicle_id, task.task_id, f"held {task.service_s:.1f} s"
            )
            v.cursor += 1
            self._start_task(mission, progress, v)

    def _blocked(
        self, mission: Mission, progress: MissionProgress, v: VehicleProgress, task: TaskProgress
    ) -> bool:
        """Whether ``v`` must wait: predecessor not done, or another vehicle working at the target.

        Only a vehicle whose own current task is at the same target, and which is not
        itself waiting, occupies it: a vehicle that passes by, or waits at its stand-off
        point near somebody else's target, does not (two such vehicles, each waiting
        beside the other's target, would wait for each other forever).
        """
        if task.predecessor is not None and progress.tasks[task.predecessor].status != "done":
            return True
        if v.hold_since_s is not None:
            return False
        near = mission.radius_m + OCCUPIED_MARGIN_M
        for other in progress.vehicles.values():
            state = self.registry.vehicles.get(other.vehicle_id)
            if other is v or other.phase not in AIRBORNE or state is None or state.position is None:
                continue
            theirs = progress.tasks.get(other.current_task or "")
            if theirs is None or theirs.target_id != task.target_id or theirs.status == "waiting":
                continue
            if math.dist(state.position, task.position) <= near:
                return True
        return False

    # --- bookkeeping ----------------------------------------------------------------------

    async def _wait_telemetry(self, fresh: asyncio.Event) -> None:
        try:
            await asyncio.wait_for(fresh.wait(), timeout=0.25)
        except TimeoutError:
            pass
        fresh.clear()

    def _fleet_time(self, progress: MissionProgress) -> float:
        times = [
            self.registry.vehicles[k].time_s
            for k in progress.vehicles
            if k in self.registry.vehicles
        ]
        return max(times, default=0.0)

    def _track(self, progress: MissionProgress) -> None:
        airborne = {}
        for v in progress.vehicles.values():
            state = self.registry.vehicles.get(v.vehicle_id)
            if state is not None and state.position is not None and v.phase in AIRBORNE:
                airborne[v.vehicle_id] = state.position
        # Separation is judged at one instant: every position carried to the newest sample's
        # time along its velocity; a vehicle whose telemetry is older than SAME_TIME_S is left
        # out of this sample (a fresh position beside a stale one is no distance at all).
        times = {k: self.registry.vehicles[k].time_s for k in airborne}
        newest = max(times.values(), default=0.0)
        airborne = {
            k: tuple(float(c + dv * (newest - times[k])) for c, dv in
                     zip(p, self.registry.vehicles[k].velocity, strict=True))
            for k, p in airborne.items() if newest - times[k] <= SAME_TIME_S
        }
        if progress.separation is not None:
            phases = {k: progress.vehicles[k].phase for k in airborne}
            for incident in progress.separation.update(airborne, progress.time_s, phases):
                a, b = incident.vehicles
                self._event(progress, "near_miss", a, None,
                            f"vehicles {a} and {b} {incident.distance_m:.2f} m apart "
                            f"({incident.phases[0]}, {incident.phases[1]}; near-miss "
                            f"distance {progress.separation.near_miss_m:g} m)")
        for v in progress.vehicles.values():
            state = self.registry.vehicles.get(v.vehicle_id)
            if (
                state is not None
                and state.position is not None
                and v.phase in ("flying", "takeoff", "landing")
            ):
                v.add_track(state.position)

    def _check_lost(self, progress: MissionProgress) -> None:
        """Vehicles gone from the mission: silent, disarmed in the air, or in another's hands.

        A mode other than GUIDED while flying is a ground station or a failsafe
        (low battery: RTL or LAND) taking the vehicle: the server lets it go. Mode
        and arming are judged only on a heartbeat heard after the server last put
        the vehicle in GUIDED, armed: heartbeats come once a second, and UDP drops some.
        """
        now = time.monotonic()
        timeout = self.settings.vehicle_timeout_s
        for v in progress.vehicles.values():
            state = self.registry.vehicles.get(v.vehicle_id)
            if v.phase in TERMINAL_PHASES or state is None:
                continue
            fresh = state.heartbeats > self._hb_mark.get(v.vehicle_id, math.inf)
            in_air = fresh and v.phase in ("flying", "returning")
            if now - state.last_seen > timeout:
                self._gone(progress, v, "vehicle_lost", f"no telemetry for {timeout:.0f} s")
            elif in_air and not state.armed:
                self._gone(progress, v, "vehicle_lost", "disarmed in the air")
            elif in_air and v.vehicle_id not in self._held and state.mode != "GUIDED":
                self._gone(
                    progress, v, "vehicle_taken", f"switched to {state.mode} by someone else"
                )

    def _vehicle_failed(self, progress: MissionProgress, v: VehicleProgress, why: str) -> None:
        self._gone(progress, v, "vehicle_failed", why, phase="failed")

    def _gone(
        self,
        progress: MissionProgress,
        v: VehicleProgress,
        kind: str,
        why: str,
        phase: str = "lost",
    ) -> None:
        """``v`` leaves the mission; its unfinished tasks go to the others at once.

        A vehicle with no unfinished task (say, lost while landing after its last) is
        only recorded: there is nothing to re-plan, and a re-plan would disturb the
        other vehicles' routes for nothing.
        """
        v.phase, v.detail = phase, why
        self._held.discard(v.vehicle_id)
        self._event(progress, kind, v.vehicle_id, None, why)
        unfinished = [
            t for t in v.route[v.cursor :] if progress.tasks[t].status not in ("done", "cancelled")
        ]
        if not unfinished:
            v.detail = f"{why} (after its last task)"
            return
        if self.realloc is not None and not self.aborting:
            self.realloc.release(v)
            self.realloc.request(f"vehicle {v.vehicle_id} {kind.removeprefix('vehicle_')}")
        else:
            self._fail_tasks(progress, v)

    def _fail_tasks(self, progress: MissionProgress, v: VehicleProgress) -> None:
        for task_id in v.route[v.cursor :]:
            if progress.tasks[task_id].status not in ("done", "cancelled"):
                progress.tasks[task_id].status = "failed"

    def _fail_remaining(self, progress: MissionProgress, why: str) -> None:
        progress.detail = why
        for v in progress.vehicles.values():
            if v.phase not in TERMINAL_PHASES:
                v.phase = "failed"
                v.detail = why
                self._fail_tasks(progress, v)

    def _event(
        self,
        progress: MissionProgress,
        kind: str,
        vehicle_id: int | None,
        task_id: str | None,
        detail: str,
    ) -> None:
        log.info(
            "mission %d t=%.1fs %s%s%s %s",
            progress.mission_id,
            progress.time_s,
            kind,
            f" vehicle {vehicle_id}" if vehicle_id else "",
            f" task {task_id}" if task_id else "",
            detail,
        )
        self.on_event(progress, kind, vehicle_id, task_id, detail)

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> asyncio.Task[None]:
        task = asyncio.get_running_loop().create_task(coro)
        self._pending.add(task)
        task.add_done_callback(self._pending.discard)
        return task


async def cancel_and_wait(tasks: Iterable[asyncio.Task[Any]]) -> None:
    """Cancel ``tasks`` and return once every one has ended.

    Cancels again while any still runs: on Python 3.11 ``asyncio.wait_for`` drops a
    cancellation that arrives just as what it awaits completes, and the telemetry
    and ACK waits complete many times a second.
    """
    pending = {t for t in tasks if not t.done()}
    while pending:
        for task in pending:
            task.cancel()
        _, pending = await asyncio.wait(pending, timeout=0.1)


def telemetry_age(state: Any, fleet_now: float, wall_now: float) -> float:
    """How old a vehicle's telemetry is at this tick [s, vehicle time]: behind the fleet's
    newest clock, or the wall time since it arrived at the vehicle's clock rate, whichever is
    more (a loaded server or SITL makes the second grow, and the safety filter with it)."""
    rate = state.recent_clock_rate() or 1.0
    waited = max(0.0, wall_now - state.position_wall) * rate
    return max(0.0, fleet_now - state.time_s, waited)


def _standoff(
    position: tuple[float, float, float], target: tuple[float, float, float], distance_m: float
) -> tuple[float, float, float]:
    """The point ``distance_m`` from ``target`` towards ``position``, at the target's altitude."""
    dx, dy = position[0] - target[0], position[1] - target[1]
    norm = math.hypot(dx, dy)
    if norm < 1e-6:
        dx, dy, norm = 1.0, 0.0, 1.0
    return (target[0] + dx / norm * distance_m, target[1] + dy / norm * distance_m, target[2])
