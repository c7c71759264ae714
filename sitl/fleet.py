"""A fleet of simulated vehicles in one world, served over MAVLink, paced by one clock."""

from __future__ import annotations

import logging
import selectors
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sitl.autopilot import Target
from sitl.batch_autopilot import BatchAutopilot, TargetArrays, state_matrix
from sitl.clock import SimClock
from sitl.frames import Home
from sitl.mavlink_endpoint import Address, FleetRouter, MavlinkEndpoint
from sitl.physics import PhysicsVariant, World, control_ratio
from sitl.px4 import Px4Link
from sitl.vehicle import SimVehicle
from sitl.vehicle_link import VehicleLink
from sitl.vehicle_models import MODELS

logger = logging.getLogger(__name__)

DEFAULT_HOME = Home(47.397742, 8.545594, 488.0)
"""The PX4 SITL default home (Zurich)."""
DEFAULT_OUTPUTS: tuple[Address, ...] = (("127.0.0.1", 14540), ("127.0.0.1", 14550))
"""The swarmlink server's port and the ground station port."""
RESERVED_SYSIDS = frozenset({245, 255})
MAX_SYSID = 250
SPAWN_ROW = 10
"""Vehicles per spawn row."""


AUTOPILOTS = ("ardupilot", "px4")
"""The autopilots a fleet can emulate (`FleetConfig.autopilot`)."""

BATCH_MIN_VEHICLES = 30
"""From this fleet size on the batched cascade beats one scalar cascade per vehicle: the
batch pays numpy's per-call cost about 100 times a step (some 190 us in flight, with
packing the states) whatever the fleet size, the scalar cascade some 7.5 us per vehicle.
Measured on a flying fleet: the scalar cascade cost 156, 220, 267 and 308 us per step at
20, 26, 32 and 40 vehicles, the batch 201, 248, 251 and 253 us."""
_NO_TARGET = Target(velocity=(0.0, 0.0, 0.0))
"""Stands in for an idle vehicle in the batch (its motors are not commanded from it)."""


@dataclass
class PhaseTimes:
    """Time spent in each phase of the main loop since start [s of `Fleet.phase_clock`]."""

    state_machine_s: float = 0.0
    """Mode logic of every vehicle (`Copter.update`) and the battery."""
    autopilot_s: float = 0.0
    """The batched cascade, with packing its states and targets."""
    physics_s: float = 0.0
    """`World.step`: rotor loads, PyBullet's step, reading the states back."""
    telemetry_s: float = 0.0
    """Building, encoding and sending the streamed messages."""
    inbound_s: float = 0.0
    """Reading and handling datagrams (`Fleet.poll` with no wait)."""
    control_steps: int = 0
    physics_steps: int = 0


class FleetError(Exception):
    """A fleet cannot start as configured (bad ids, port in use, ...)."""


@dataclass
class FleetConfig:
    """Everything a fleet needs; the defaults run with nothing configured."""

    vehicles: int = 6
    model: str = "quad"
    speedup: float = 1.0
    """Sim seconds per wall second; 0 or inf: as fast as possible."""
    sysid_start: int = 1
    bind_host: str = "127.0.0.1"
    base_port: int = 14580
    """Vehicle `sysid` binds UDP port base_port + sysid."""
    outputs: list[Address] = field(default_factory=lambda: list(DEFAULT_OUTPUTS))
    home: Home = DEFAULT_HOME
    spacing_m: float = 5.0
    """Distance between neighbouring spawn points [m]."""
    physics_hz: float = 240.0
    control_hz: float = 240.0
    variant: PhysicsVariant = PhysicsVariant.PYB_DRAG
    gui: bool = False
    status_period_s: float = 10.0
    """Wall seconds between status log lines."""
    autopilot: str = "ardupilot"
    """What every vehicle of the fleet emulates: "ardupilot" (ArduCopter) or "px4"."""
    relay: bool = False
    """Every vehicle's port also answers for the rest of the fleet (one shared port); off,
    each port answers only for its own vehicle, as ArduPilot and PX4 SITL instances do."""

    @property
    def sysids(self) -> range:
        """The system ids of the fleet."""
        return range(self.sysid_start, self.sysid_start + self.vehicles)

    def validate(self) -> None:
        """Raise FleetError (or ValueError for rates) if the configuration cannot run."""
        if self.vehicles < 1:
            raise FleetError(f"need at least one vehicle, got {self.vehicles}")
        ids = self.sysids
        if ids.start < 1 or ids[-1] > MAX_SYSID:
            raise FleetError(f"system ids {ids.start}..{ids[-1]} must lie within 1..{MAX_SYSID}")
        clash = sorted(RESERVED_SYSIDS.intersection(ids))
        if clash:
            raise FleetError(f"system ids {ids.start}..{ids[-1]} include reserved id {clash[0]}")
        if self.autopilot not in AUTOPILOTS:
            raise FleetError(f"unknown autopilot {self.autopilot!r}; choose from {AUTOPILOTS}")
        if self.model not in MODELS:
            raise FleetError(f"unknown model {self.model!r}; choose from {sorted(MODELS)}")
        if self.base_port + ids[-1] > 65535 or self.base_port + ids.start < 1:
            raise FleetError(
                f"ports {self.base_port + ids.start}..{self.base_port + ids[-1]} invalid"
            )
        control_ratio(self.physics_hz, self.control_hz)


def spawn_point(sysid: int, spacing_m: float) -> tuple[float, float, float]:
    """Spawn position of `sysid` [m; ENU from home]: rows of ten, east then north.

    Derived from the id alone, so processes with different id ranges never
    put two vehicles on the same spot.
    """
    k = sysid - 1
    return ((k % SPAWN_ROW) * spacing_m, (k // SPAWN_ROW) * spacing_m, 0.0)


class Fleet:
    """Builds the world, the vehicles and their endpoints, and runs the main loop."""

    def __init__(self, config: FleetConfig) -> None:
        config.validate()
        self.config = config
        self.ratio = control_ratio(config.physics_hz, config.control_hz)
        self.clock = SimClock(1.0 / config.control_hz, config.speedup)
        self.world = World(config.physics_hz, config.variant, config.gui)
        self.vehicles: list[SimVehicle] = []
        self.links: list[VehicleLink] = []
        self.times = PhaseTimes()
        """Where the main loop's time goes (read by the benchmark)."""
        self.phase_clock: Callable[[], float] = time.perf_counter
        """Clock of `times` [s]; the benchmark uses CPU time, which a busy machine does not
        inflate."""
        self._selector = selectors.DefaultSelector()
        self.router: FleetRouter | None = FleetRouter() if config.relay else None
        """With `FleetConfig.relay`, any vehicle's socket reaches every vehicle of the fleet."""
        self._stop = False
        model = MODELS[config.model]
        self.autopilot: BatchAutopilot | None = None
        """Every vehicle's cascade in one batch (column i: `vehicles[i]`); None: each its own."""
        if config.vehicles >= BATCH_MIN_VEHICLES:
            self.autopilot = BatchAutopilot(model, config.vehicles, self.clock.dt)
        self._engaged = np.zeros(config.vehicles, dtype=bool)
        """Which vehicles flew a target last step (their cascades are reset as they engage)."""
        self._engaged_list = [False] * config.vehicles
        """The same for the scalar cascades."""
        self._packed: tuple[list[Target], TargetArrays] | None = None
        try:
            for sysid in config.sysids:
                self._add(sysid)
        except BaseException:
            self.close()
            raise
        ids = config.sysids
        logger.info(
            "%d %s %s vehicles up: sysids %d..%d on udp %s:%d..%d, outputs %s, speed-up %g",
            len(ids), config.autopilot, model.name, ids.start, ids[-1], config.bind_host,
            config.base_port + ids.start, config.base_port + ids[-1],
            ", ".join(f"{h}:{p}" for h, p in config.outputs) or "none", config.speedup,
        )  # fmt: skip

    def _add(self, sysid: int) -> None:
        cfg = self.config
        port = cfg.base_port + sysid
        try:
            endpoint = MavlinkEndpoint(sysid, (cfg.bind_host, port), cfg.outputs)
        except OSError as exc:
            raise FleetError(f"cannot bind udp {cfg.bind_host}:{port} for sysid {sysid}: "
                             f"{exc.strerror or exc}") from exc  # fmt: skip
        self._selector.register(endpoint.sock, selectors.EVENT_READ, endpoint)
        if self.router is not None:
            self.router.add(endpoint)
        vehicle = SimVehicle(
            sysid, MODELS[cfg.model], self.world, spawn_point(sysid, cfg.spacing_m),
            self.clock.dt,
        )  # fmt: skip
        self.vehicles.append(vehicle)
        link = Px4Link if cfg.autopilot == "px4" else VehicleLink
        self.links.append(link(vehicle, endpoint, cfg.home, lambda: self.clock.time_s))

    def step(self) -> None:
        """One control step: state machines, the batched autopilot, then the physics steps."""
        clock, times = self.phase_clock, self.times
        t0 = clock()
        now = self.clock.time_s
        targets = [vehicle.plan(now) for vehicle in self.vehicles]
        t1 = clock()
        rows = self._autopilot(targets)
        t2 = clock()
        for vehicle, row in zip(self.vehicles, rows, strict=True):
            vehicle.command(row)
        t3 = clock()
        for _ in range(self.ratio):
            self.world.step()
        self.clock.advance()
        t4 = clock()
        now = self.clock.time_s
        for link in self.links:
            link.service(now)
        t5 = clock()
        times.state_machine_s += (t1 - t0) + (t3 - t2)
        times.autopilot_s += t2 - t1
        times.physics_s += t4 - t3
        times.telemetry_s += t5 - t4
        times.control_steps += 1
        times.physics_steps += self.ratio

    def _autopilot(self, targets: list[Target | None]) -> list[list[float]]:
        """Motor speeds [rpm] of every vehicle (idle or stopped where it flies no target)."""
        if self.autopilot is None:
            return self._scalar(targets)
        engaged = np.fromiter((t is not None for t in targets), dtype=bool, count=len(targets))
        fresh = engaged & ~self._engaged
        self._engaged = engaged
        if not engaged.any():
            return [[v.idle_rpm] * 4 for v in self.vehicles]
        if fresh.any():
            self.autopilot.reset(fresh)
        states = state_matrix([vehicle.state for vehicle in self.vehicles])
        rpm: list[list[float]] = self.autopilot.update(states, self._pack(targets)).T.tolist()
        for i, target in enumerate(targets):
            if target is None:
                idle = self.vehicles[i].idle_rpm
                rpm[i] = [idle, idle, idle, idle]
        return rpm

    def _scalar(self, targets: list[Target | None]) -> list[list[float]]:
        """One scalar cascade per vehicle (`BATCH_MIN_VEHICLES`), reset when it engages."""
        rows: list[list[float]] = []
        engaged = self._engaged_list
        for i, (vehicle, target) in enumerate(zip(self.vehicles, targets, strict=True)):
            if target is None:
                engaged[i] = False
                idle = vehicle.idle_rpm
                rows.append([idle, idle, idle, idle])
                continue
            autopilot = vehicle.autopilot
            if not engaged[i]:
                engaged[i] = True
                autopilot.reset()
            rows.append(autopilot.update(vehicle.state, target))
        return rows

    def _pack(self, targets: list[Target | None]) -> TargetArrays:
        """The targets as arrays, repacked only when one changed (targets are immutable)."""
        flown = [_NO_TARGET if t is None else t for t in targets]
        last = self._packed
        if last is None or any(a is not b for a, b in zip(flown, last[0], strict=True)):
            self._packed = last = (flown, TargetArrays.from_targets(flown))
        return last[1]

    def poll(self, timeout_s: float = 0.0) -> None:
        """Service every endpoint with waiting datagrams, waiting up to `timeout_s` [s]."""
        for key, _events in self._selector.select(timeout_s):
            key.data.poll()

    def run(self, duration_s: float | None = None) -> None:
        """Run until `stop` is called or `duration_s` [s sim] has passed."""
        end = None if duration_s is None else duration_s - 0.5 * self.clock.dt
        next_status = time.monotonic() + self.config.status_period_s
        self.clock.achieved_speedup()
        while not self._stop and (end is None or self.clock.time_s < end):
            self.step()
            t0 = self.phase_clock()
            self.poll(0.0)
            self.times.inbound_s += self.phase_clock() - t0
            wait = self.clock.wait_s()
            while wait > 0.0 and not self._stop:
                self.poll(wait)
                wait = self.clock.wait_s()
            if time.monotonic() >= next_status:
                next_status += self.config.status_period_s
                self._log_status()

    def _log_status(self) -> None:
        armed = sum(1 for v in self.vehicles if v.copter.armed)
        logger.info(
            "sim time %.1f s, achieved speed-up %.2f, %d/%d armed",
            self.clock.time_s, self.clock.achieved_speedup(), armed, len(self.vehicles),
        )  # fmt: skip

    def stop(self) -> None:
        """Ask `run` to return after the present step (safe from signal handlers)."""
        self._stop = True

    def close(self) -> None:
        """Close every socket and disconnect the physics client."""
        for link in self.links:
            link.endpoint.close()
        self._selector.close()
        self.world.close()

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
