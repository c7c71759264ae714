"""One simulated vehicle: physics body, battery, parameters, state machine, autopilot."""

from __future__ import annotations

from collections.abc import Sequence

from sitl.autopilot import Autopilot, Target, Vec3
from sitl.battery import Battery
from sitl.copter import Copter
from sitl.failsafe import Failsafes
from sitl.params import ParamTable
from sitl.physics import RigidState, World
from sitl.vehicle_models import VehicleModel


class SimVehicle:
    """Everything one MAVLink system id owns inside the shared world.

    Args:
        sysid: MAVLink system id.
        model: Airframe.
        world: The shared physics world (the body is added to it).
        spawn_enu: Where the vehicle starts and RTL returns to [m; ENU].
        control_dt: Control period [s].
    """

    def __init__(
        self, sysid: int, model: VehicleModel, world: World, spawn_enu: Vec3, control_dt: float
    ) -> None:
        self.sysid = sysid
        self.model = model
        self.world = world
        self.spawn_enu = spawn_enu
        self.control_dt = control_dt
        self.index = world.add_vehicle(model, spawn_enu)
        self.params = ParamTable(sysid, model)
        self.battery = Battery(model.battery)
        self.copter = Copter(self.params, self.battery, spawn_enu, model.limits.decel_xy_mps2)
        self.copter.state = self.state
        self.copter.failsafe = Failsafes()
        self.autopilot = Autopilot(model, control_dt)
        self._hover_w2 = 4.0 * model.hover_rpm**2
        self._engaged = False

    @property
    def state(self) -> RigidState:
        """Latest kinematic state (ground reference point, ENU)."""
        return self.world.state(self.index)

    @property
    def thrust_ratio(self) -> float:
        """Total rotor thrust over the hover thrust [-]."""
        w0, w1, w2, w3 = self.world.motor_speeds(self.index)
        return (w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3) / self._hover_w2

    def control_step(self, now: float) -> None:
        """Run the state machine and the autopilot once; command the motors."""
        target = self.plan(now)
        if target is None:
            rpm = self.idle_rpm
            self.command((rpm, rpm, rpm, rpm))
            return
        if not self._engaged:
            self.autopilot.reset()
            self._engaged = True
        self.command(self.autopilot.update(self.state, target))

    def plan(self, now: float) -> Target | None:
        """Run the state machine once; the autopilot's target, or None for motors idle/off.

        The first half of `control_step`, for a fleet that runs every vehicle's
        autopilot in one batch (`sitl.batch_autopilot`) between `plan` and `command`.
        """
        if self.world.contacts:  # almost always empty: no call per vehicle
            contact = self.world.take_contact(self.index)
            if contact is not None:
                self.copter.contact(contact)
        target = self.copter.update(self.state, now, self.control_dt)
        if target is None:
            self._engaged = False
        return target

    @property
    def idle_rpm(self) -> float:
        """Motor speed while no target is flown [rpm]: idle when armed, else stopped."""
        return self.model.idle_rpm if self.copter.armed else 0.0

    def command(self, rpm: Sequence[float]) -> None:
        """Command the four motor speeds [rpm] and draw the battery for one control step."""
        self.world.set_motor_speeds(self.index, rpm)
        self.battery.update(self.thrust_ratio, self.control_dt)
