"""One vehicle in its own world, stepped by hand: real physics, no sockets."""

from __future__ import annotations

from collections.abc import Callable

from sitl.copter import BOOT_S, LandedState, Mode, Result
from sitl.physics import World
from sitl.vehicle import SimVehicle
from sitl.vehicle_models import QUAD_1500

HZ = 240.0


class Sim:
    """A vehicle at `spawn` that has finished booting."""

    def __init__(self, spawn: tuple[float, float, float] = (3.0, 4.0, 0.0)) -> None:
        self.world = World(HZ)
        self.v = SimVehicle(1, QUAD_1500, self.world, spawn, 1.0 / HZ)
        self.t = 0.0
        self.every: Callable[[float], None] | None = None
        """Called once per 0.1 s of sim time (a ground station's heartbeat, say)."""
        self.run(BOOT_S + 0.05)

    @property
    def copter(self):  # noqa: ANN201 - the vehicle's Copter
        return self.v.copter

    def run(self, seconds: float) -> None:
        steps = round(seconds * HZ)
        for k in range(steps):
            if self.every is not None and k % 24 == 0:
                self.every(self.t)
            self.v.control_step(self.t)
            self.world.step()
            self.t += 1.0 / HZ

    def run_until(self, cond: Callable[[], bool], limit_s: float) -> float:
        start = self.t
        while not cond():
            assert self.t - start < limit_s, "condition not reached in time"
            self.run(0.1)
        return self.t - start

    def airborne(self, alt: float = 5.0) -> None:
        c = self.v.copter
        assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED
        assert c.arm() is Result.ACCEPTED
        assert c.takeoff(alt) is Result.ACCEPTED
        self.run_until(lambda: c.landed is LandedState.IN_AIR, 10.0)

    def texts(self) -> list[str]:
        return [text for _severity, text in self.v.copter.texts]

    def close(self) -> None:
        self.world.close()
