"""Rigid-body physics of a fleet of quadrotors in one PyBullet world.

Every vehicle is a single PyBullet body built from a primitive box with the
model's mass and inertia. Each physics step applies, per vehicle, the rotor
thrusts F_i = kf * w_i^2 along body z at the rotor positions (summed into one
force and one moment about the centre of mass, which is the same thing), the
rotor drag torques km * w_i^2 about body z with the rotors' spin directions,
and the aerodynamic effects of the chosen `PhysicsVariant`, then calls
``stepSimulation`` once for the whole fleet. The loop uses scalar arithmetic
only: tiny numpy arrays per call would cost more than the physics.

After each step the contacts PyBullet's step has already found are read
back: with one ``getContactPoints`` call for the whole world while no vehicle
stands on the ground (an empty answer while all fly), else one call per
vehicle that does not stand still on the ground, so a landed fleet's resting
contacts cost nothing. A vehicle's contact with another vehicle, or with the
ground or any other body at a closing speed of at least
`World.impact_floor_mps`, is kept (the hardest one per vehicle) until
`World.take_contact` reads it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import pybullet as p

from sitl.aero import drag_force, ground_effect
from sitl.vehicle_models import GRAVITY_MPS2, VehicleModel

logger = logging.getLogger(__name__)

RESTING_Z_M = 0.05
"""A vehicle whose ground reference point is lower than this [m] stands on the flat ground."""
SPIN_CCW = (1.0, 1.0, -1.0, -1.0)
"""Spin direction of rotors 0..3 seen from above (+1 counter-clockwise)."""


class PhysicsVariant(Enum):
    """Which effects the physics step models on top of rigid-body dynamics."""

    PYB = "pyb"
    """Rotor thrust and torque only."""
    PYB_DRAG = "pyb_drag"
    """Plus airframe drag (the default)."""
    PYB_GND_DRAG = "pyb_gnd_drag"
    """Plus airframe drag and ground effect."""


@dataclass(frozen=True, slots=True)
class Contact:
    """A vehicle touched something during a physics step."""

    other: int | None
    """Index of the vehicle it touched; None: the ground or another body that is no vehicle."""
    speed_mps: float
    """Closing speed along the contact normal just before the step [m/s]."""


def rotor_positions(arm_m: float) -> tuple[tuple[float, float], ...]:
    """Rotor (x, y) positions [m; body FLU] in ArduCopter X order.

    Motor 1 front-right, 2 back-left (both counter-clockwise), 3 front-left,
    4 back-right (both clockwise), as indices 0..3.
    """
    d = arm_m / math.sqrt(2.0)
    return ((d, -d), (-d, d), (d, d), (-d, -d))


def control_ratio(physics_hz: float, control_hz: float) -> int:
    """Physics steps per control step; raises ValueError unless it is a whole number."""
    if physics_hz <= 0 or control_hz <= 0:
        raise ValueError(
            f"rates must be positive (physics {physics_hz} Hz, control {control_hz} Hz)"
        )
    ratio = physics_hz / control_hz
    if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
        raise ValueError(
            f"physics rate {physics_hz} Hz must be a whole multiple of the control rate "
            f"{control_hz} Hz"
        )
    return int(round(ratio))


class RigidState:
    """Kinematic state of one vehicle, refreshed after every physics step.

    Position is the vehicle's ground reference point: the centre of mass
    lowered by the model's landed centre-of-mass height, so it reads z = 0
    when the vehicle stands on the ground.
    """

    __slots__ = ("x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "p", "q", "r", "rot")

    def __init__(self) -> None:
        self.x = self.y = self.z = 0.0
        """Position [m; world ENU]."""
        self.qx = self.qy = self.qz = 0.0
        self.qw = 1.0
        """Attitude quaternion (x, y, z, w) of the FLU body in the ENU world."""
        self.vx = self.vy = self.vz = 0.0
        """Velocity [m/s; world ENU]."""
        self.p = self.q = self.r = 0.0
        """Body rates [rad/s; body FLU]."""
        self.rot: list[float] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        """Body-to-world rotation matrix, row-major."""

    @property
    def position(self) -> tuple[float, float, float]:
        """Position [m; world ENU]."""
        return (self.x, self.y, self.z)

    @property
    def velocity(self) -> tuple[float, float, float]:
        """Velocity [m/s; world ENU]."""
        return (self.vx, self.vy, self.vz)

    @property
    def yaw(self) -> float:
        """Heading of body x [rad; counter-clockwise from east]."""
        return math.atan2(self.rot[3], self.rot[0])


def _clip(w: float, top: float) -> float:
    """`w` within [0, top] (NaN stays NaN, as min(max(w, 0), top))."""
    w = 0.0 if w < 0.0 else w
    return top if top < w else w


def _quat_to_rot(qx: float, qy: float, qz: float, qw: float) -> list[float]:
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    return [
        1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
    ]  # fmt: skip


class _Body:
    __slots__ = ("uid", "model", "rpm", "rpm_cmd", "state", "rotors", "km_over_kf", "com_h",
                 "resting")  # fmt: skip

    def __init__(self, uid: int, model: VehicleModel) -> None:
        self.uid = uid
        self.model = model
        self.rpm = [0.0, 0.0, 0.0, 0.0]
        self.rpm_cmd = [0.0, 0.0, 0.0, 0.0]
        self.state = RigidState()
        self.rotors = rotor_positions(model.arm_m)
        self.km_over_kf = model.km / model.kf
        self.com_h = model.com_height_m
        self.resting = False
        """Standing on the ground, not descending: its contacts are not read."""


class World:
    """One PyBullet world holding every simulated vehicle.

    Args:
        physics_hz: Physics step rate [Hz].
        variant: Aerodynamic effects to model.
        gui: Open the PyBullet GUI instead of the headless DIRECT client.
    """

    def __init__(
        self,
        physics_hz: float = 240.0,
        variant: PhysicsVariant = PhysicsVariant.PYB_DRAG,
        gui: bool = False,
    ) -> None:
        self.dt = 1.0 / physics_hz
        """Physics step [s]."""
        self.variant = variant
        self.client: int = p.connect(p.GUI if gui else p.DIRECT)
        self._gui = gui
        self._bodies: list[_Body] = []
        self._index_of: dict[int, int] = {}
        """PyBullet body id -> vehicle index."""
        self.contacts: dict[int, Contact] = {}
        """Hardest contact per vehicle index since `take_contact` last read it."""
        self.impact_floor_mps = 0.25
        """Contacts with bodies other than vehicles count from this closing speed [m/s]:
        standing on the ground and taking off are no contacts worth a report."""
        self._resting = 0
        """Vehicles standing on the ground after the last step."""
        self._snapshots: dict[int, list[tuple[list[float], list[float]]]] = {}
        self.wind_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)
        """Steady wind [m/s; ENU]: drag acts on the velocity relative to the air."""
        cid = self.client
        p.setGravity(0.0, 0.0, -GRAVITY_MPS2, physicsClientId=cid)
        p.setTimeStep(self.dt, physicsClientId=cid)
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        self.ground = p.createMultiBody(0.0, plane, physicsClientId=cid)
        logger.debug("PyBullet client %d at %.0f Hz, %s", cid, physics_hz, variant.value)

    def set_rate(self, physics_hz: float) -> None:
        """Change the physics step rate [Hz] (an external autopilot's frame rate)."""
        if not physics_hz > 0.0:
            raise ValueError(f"physics rate must be positive, got {physics_hz} Hz")
        self.dt = 1.0 / physics_hz
        p.setTimeStep(self.dt, physicsClientId=self.client)

    def add_vehicle(
        self, model: VehicleModel, position_enu: Sequence[float], yaw_enu: float = 0.0
    ) -> int:
        """Create a vehicle body standing at `position_enu` [m]; returns its index."""
        cid = self.client
        shape = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=list(model.half_extents_m), physicsClientId=cid
        )
        visual = -1
        if self._gui:
            visual = p.createVisualShape(
                p.GEOM_BOX, halfExtents=list(model.half_extents_m),
                rgbaColor=[0.2, 0.4, 0.9, 1.0], physicsClientId=cid,
            )  # fmt: skip
        x, y, z = position_enu
        uid = p.createMultiBody(
            baseMass=model.mass_kg,
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=visual,
            basePosition=[x, y, z + model.com_height_m],
            baseOrientation=p.getQuaternionFromEuler([0.0, 0.0, yaw_enu]),
            physicsClientId=cid,
        )
        p.changeDynamics(
            uid, -1, localInertiaDiagonal=[model.ixx, model.iyy, model.izz],
            linearDamping=0.0, angularDamping=0.0, physicsClientId=cid,
        )  # fmt: skip
        body = _Body(uid, model)
        self._index_of[uid] = len(self._bodies)
        self._bodies.append(body)
        self._read_state(body)
        return len(self._bodies) - 1

    def reset_vehicle(
        self,
        index: int,
        position_enu: Sequence[float],
        yaw_enu: float = 0.0,
        motor_rpm: float = 0.0,
    ) -> None:
        """Put a vehicle back at `position_enu` [m], still, all motors at `motor_rpm`."""
        body = self._bodies[index]
        x, y, z = position_enu
        cid = self.client
        p.resetBasePositionAndOrientation(
            body.uid, [x, y, z + body.model.com_height_m],
            p.getQuaternionFromEuler([0.0, 0.0, yaw_enu]), physicsClientId=cid,
        )  # fmt: skip
        p.resetBaseVelocity(body.uid, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        body.rpm = [motor_rpm] * 4
        body.rpm_cmd = [motor_rpm] * 4
        self.contacts.pop(index, None)
        self._read_state(body)

    def snapshot(self) -> int:
        """Save the whole world (PyBullet state and motor lags); an id for `restore`."""
        sid = int(p.saveState(physicsClientId=self.client))
        self._snapshots[sid] = [(list(b.rpm), list(b.rpm_cmd)) for b in self._bodies]
        return sid

    def restore(self, snapshot_id: int) -> None:
        """Put the world back as `snapshot` saved it, and forget the snapshot."""
        p.restoreState(stateId=snapshot_id, physicsClientId=self.client)
        p.removeState(snapshot_id, physicsClientId=self.client)
        self.contacts.clear()
        for body, (rpm, cmd) in zip(self._bodies, self._snapshots.pop(snapshot_id), strict=True):
            body.rpm, body.rpm_cmd = rpm, cmd
            self._read_state(body)

    def __len__(self) -> int:
        return len(self._bodies)

    def body_id(self, index: int) -> int:
        """PyBullet body unique id of vehicle `index` (for direct PyBullet access)."""
        return self._bodies[index].uid

    def state(self, index: int) -> RigidState:
        """Latest state of vehicle `index` (a live object, updated every step)."""
        return self._bodies[index].state

    def motor_speeds(self, index: int) -> tuple[float, ...]:
        """Actual motor speeds [rpm] of vehicle `index`, after the motor lag."""
        return tuple(self._bodies[index].rpm)

    def set_motor_speeds(self, index: int, rpm: Sequence[float]) -> None:
        """Command the four motor speeds [rpm] of vehicle `index` (clipped to the model)."""
        body = self._bodies[index]
        top = body.model.max_rpm
        w0, w1, w2, w3 = rpm  # unrolled: every vehicle's every control step
        body.rpm_cmd = [_clip(float(w0), top), _clip(float(w1), top), _clip(float(w2), top),
                        _clip(float(w3), top)]  # fmt: skip

    def step(self) -> None:
        """Apply rotor and aerodynamic loads to every vehicle and advance one step."""
        cid = self.client
        dt = self.dt
        drag = self.variant is not PhysicsVariant.PYB
        gnd = self.variant is PhysicsVariant.PYB_GND_DRAG
        for body in self._bodies:
            self._apply_loads(body, dt, drag, gnd, cid)
        p.stepSimulation(physicsClientId=cid)
        if self._resting == 0:
            found = p.getContactPoints(physicsClientId=cid)
        else:
            found = [c for b in self._bodies if not b.resting
                     for c in p.getContactPoints(bodyA=b.uid, physicsClientId=cid)]  # fmt: skip
        if found:
            self._note_contacts(found)  # before the states move on: closing speeds need them
        resting = 0
        for body in self._bodies:
            resting += self._read_state(body)
        self._resting = resting

    def take_contact(self, index: int) -> Contact | None:
        """The hardest contact of vehicle `index` since the last call, or None."""
        if not self.contacts:
            return None
        return self.contacts.pop(index, None)

    def _note_contacts(self, found: Sequence[tuple]) -> None:
        """Keep the hardest contact per vehicle (contact tuples as getContactPoints gives them)."""
        index_of, bodies, floor = self._index_of, self._bodies, self.impact_floor_mps
        for point in found:
            a, b, normal = point[1], point[2], point[7]  # the normal on B points towards A
            i, j = index_of.get(a), index_of.get(b)
            if i is None and j is None:
                continue
            va = bodies[i].state.velocity if i is not None else self._velocity(a)
            vb = bodies[j].state.velocity if j is not None else self._velocity(b)
            closing = -((va[0] - vb[0]) * normal[0] + (va[1] - vb[1]) * normal[1]
                        + (va[2] - vb[2]) * normal[2])  # fmt: skip
            if i is not None and j is not None:
                self._keep(i, Contact(j, closing))
                self._keep(j, Contact(i, closing))
            elif closing >= floor:
                self._keep(i if i is not None else j, Contact(None, closing))  # type: ignore[arg-type]

    def _keep(self, index: int, contact: Contact) -> None:
        last = self.contacts.get(index)
        if last is None or contact.speed_mps > last.speed_mps:
            self.contacts[index] = contact

    def _velocity(self, uid: int) -> tuple[float, float, float]:
        if uid == self.ground:
            return (0.0, 0.0, 0.0)
        lin, _ang = p.getBaseVelocity(uid, physicsClientId=self.client)
        return (lin[0], lin[1], lin[2])

    def _apply_loads(self, body: _Body, dt: float, drag: bool, gnd: bool, cid: int) -> None:
        m = body.model
        alpha = min(1.0, dt / m.motor_tau_s)
        rpm, cmd = body.rpm, body.rpm_cmd
        thrust = tx = ty = tz = 0.0
        for i in range(4):
            w = rpm[i] + alpha * (cmd[i] - rpm[i])
            rpm[i] = w
            f = m.kf * w * w
            rx, ry = body.rotors[i]
            thrust += f
            tx += ry * f
            ty -= rx * f
            tz -= SPIN_CCW[i] * body.km_over_kf * f
        s = body.state
        if gnd:
            gain = ground_effect(s.z, m.rotor_radius_m)
            thrust, tx, ty = thrust * gain, tx * gain, ty * gain
        r = s.rot
        fx, fy, fz = thrust * r[2], thrust * r[5], thrust * r[8]
        if drag:
            wx, wy, wz = self.wind_enu
            dx, dy, dz = drag_force(s.vx - wx, s.vy - wy, s.vz - wz, m.drag_lin, m.drag_quad)
            fx, fy, fz = fx + dx, fy + dy, fz + dz
        com = [s.x, s.y, s.z + body.com_h]
        p.applyExternalForce(body.uid, -1, [fx, fy, fz], com, p.WORLD_FRAME, physicsClientId=cid)
        torque = [
            r[0] * tx + r[1] * ty + r[2] * tz,
            r[3] * tx + r[4] * ty + r[5] * tz,
            r[6] * tx + r[7] * ty + r[8] * tz,
        ]
        p.applyExternalTorque(body.uid, -1, torque, p.WORLD_FRAME, physicsClientId=cid)

    def _read_state(self, body: _Body) -> bool:
        """Refresh `body.state`; True if the body stands on the ground."""
        cid = self.client
        pos, orn = p.getBasePositionAndOrientation(body.uid, physicsClientId=cid)
        lin, ang = p.getBaseVelocity(body.uid, physicsClientId=cid)
        s = body.state
        s.x, s.y, s.z = pos[0], pos[1], pos[2] - body.com_h
        s.qx, s.qy, s.qz, s.qw = orn
        s.vx, s.vy, s.vz = lin
        r = _quat_to_rot(orn[0], orn[1], orn[2], orn[3])
        s.rot = r
        wx, wy, wz = ang
        s.p = r[0] * wx + r[3] * wy + r[6] * wz
        s.q = r[1] * wx + r[4] * wy + r[7] * wz
        s.r = r[2] * wx + r[5] * wy + r[8] * wz
        body.resting = resting = s.z < RESTING_Z_M and s.vz > -self.impact_floor_mps
        return resting

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            except p.error:
                logger.debug("PyBullet client %d already gone", self.client)
            self.client = -1
