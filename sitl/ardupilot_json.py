"""Our PyBullet vehicles as the physics of ArduPilot's own SITL (its JSON interface).

ArduPilot SITL started with ``--model JSON`` sends, once per loop, a binary
servo packet to UDP port 9002 + 10 * instance::

    uint16 magic (18458; 29569 with 32 channels), uint16 frame_rate [Hz],
    uint32 frame_count, uint16 pwm[16 or 32] [us]      (little-endian, packed)

and waits for one line of JSON back, to the address the packet came from:
``timestamp`` [s physics time], ``imu.gyro`` [rad/s, body FRD],
``imu.accel_body`` [m/s^2 specific force, body FRD], ``position`` and
``velocity`` [m, m/s NED], ``attitude`` [roll, pitch, yaw rad] and
``quaternion`` [w, x, y, z]. ArduPilot's clock follows the timestamp, so the
world steps exactly once per new frame, by 1 / frame_rate. A repeated frame
count (ArduPilot re-sends when it hears nothing) is answered again without
stepping; a smaller count means that SITL restarted, and its vehicle is put
back on its spawn point.

Several instances share one world in lockstep: the world steps when every
live instance has sent its next frame. An instance silent for `stale_s` wall
seconds drops out of the barrier, so a crashed SITL never freezes the rest.
"""

from __future__ import annotations

import json
import logging
import math
import selectors
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from sitl.frames import enu_to_ned, flu_to_frd, rot_enu_flu_to_euler_ned_frd, yaw_ned_to_enu
from sitl.physics import World
from sitl.vehicle_models import GRAVITY_MPS2, VehicleModel

logger = logging.getLogger(__name__)

SERVO_MAGIC_16 = 18458
SERVO_MAGIC_32 = 29569
_SERVO_16 = struct.Struct("<HHI16H")
_SERVO_32 = struct.Struct("<HHI32H")
BASE_PORT = 9002
PORT_STRIDE = 10
"""Instance i listens on BASE_PORT + PORT_STRIDE * i, as ArduPilot's ``-I`` expects."""
PWM_MIN_US, PWM_MAX_US = 1000.0, 2000.0
MIN_RATE_HZ, MAX_RATE_HZ = 50.0, 4000.0
"""Frame rates outside these are clamped (ArduPilot's own guidance: above the 400 Hz loop)."""


@dataclass(frozen=True)
class ServoPacket:
    """One frame from ArduPilot."""

    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]


def parse_servo_packet(data: bytes) -> ServoPacket | None:
    """Decode a servo packet; None when the size or magic is not ArduPilot's."""
    for layout, magic in ((_SERVO_16, SERVO_MAGIC_16), (_SERVO_32, SERVO_MAGIC_32)):
        if len(data) == layout.size:
            fields = layout.unpack(data)
            if fields[0] != magic:
                return None
            return ServoPacket(fields[1], fields[2], tuple(fields[3:]))
    return None


def pwm_to_rpm(pwm_us: float, model: VehicleModel) -> float:
    """Motor speed [rpm] for an ESC pulse: linear from stop (1000 us) to full (2000 us)."""
    frac = (pwm_us - PWM_MIN_US) / (PWM_MAX_US - PWM_MIN_US)
    return min(max(frac, 0.0), 1.0) * model.max_rpm


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """(w, x, y, z) of the aerospace Z-Y-X Euler angles [rad] (FRD body in NED)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


@dataclass
class JsonStats:
    """Counters of one instance's link."""

    frames: int = 0
    """New frames, each one physics step."""
    repeats: int = 0
    """Frames seen again (answered again, not stepped)."""
    resets: int = 0
    """Frame count went backwards: SITL restarted, vehicle reset."""
    lost: int = 0
    """Frame counts skipped over."""
    rejected: int = 0
    """Datagrams that were not servo packets."""


@dataclass
class _Instance:
    index: int
    sock: socket.socket
    spawn_enu: tuple[float, float, float]
    stats: JsonStats = field(default_factory=JsonStats)
    peer: tuple[str, int] | None = None
    last_count: int | None = None
    pending: ServoPacket | None = None
    last_seen: float = -math.inf
    reply: bytes = b""
    v_prev: tuple[float, float, float] = (0.0, 0.0, 0.0)


class ArduPilotJsonServer:
    """Serves vehicles of one world to ArduPilot SITL instances, one UDP port each.

    Args:
        world: The physics world (its step rate follows ArduPilot's frame rate).
        model: Airframe of every vehicle (an ArduCopter quad X: motors 1..4 =
            front-right, back-left, front-left, back-right).
        spawns_enu: Where each instance's vehicle starts, facing north [m; ENU];
            positions are reported relative to it, so each SITL sees its own home
            as origin.
        host: Address to bind.
        base_port: Port of instance 0.
        stale_s: Wall seconds of silence after which an instance leaves the lockstep.
        wall: Monotonic wall clock [s] (injectable for tests).

    Raises:
        OSError: A port cannot be bound.
    """

    def __init__(
        self,
        world: World,
        model: VehicleModel,
        spawns_enu: Sequence[tuple[float, float, float]],
        host: str = "127.0.0.1",
        base_port: int = BASE_PORT,
        stale_s: float = 2.0,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self.world = world
        self.model = model
        self.time_s = 0.0
        """Physics time sent as ``timestamp`` [s]."""
        self.stale_s = stale_s
        self._wall = wall
        self._yaw_enu = yaw_ned_to_enu(0.0)
        self._selector = selectors.DefaultSelector()
        self.instances: list[_Instance] = []
        try:
            for i, spawn in enumerate(spawns_enu):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self.instances.append(_Instance(i, sock, spawn))
                sock.bind((host, base_port + PORT_STRIDE * i))
                sock.setblocking(False)
                self._selector.register(sock, selectors.EVENT_READ, self.instances[-1])
                world.add_vehicle(model, spawn, self._yaw_enu)
        except BaseException:
            self.close()
            raise

    def port(self, instance: int) -> int:
        """The UDP port instance `instance` listens on."""
        return int(self.instances[instance].sock.getsockname()[1])

    def poll(self, timeout_s: float = 0.0) -> int:
        """Read waiting packets (waiting up to `timeout_s` [s]); returns physics steps taken."""
        for key, _events in self._selector.select(timeout_s):
            self._drain(key.data)
        return self._maybe_step()

    def serve(self, should_stop: Callable[[], bool], duration_s: float | None = None) -> None:
        """Answer ArduPilot until `should_stop()` or `duration_s` [s physics] has passed."""
        while not should_stop() and (duration_s is None or self.time_s < duration_s):
            self.poll(0.1)

    def _drain(self, inst: _Instance) -> None:
        while True:
            try:
                data, addr = inst.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                logger.debug("instance %d: receive error %s", inst.index, exc)
                return
            self._on_datagram(inst, data, (addr[0], addr[1]))

    def _on_datagram(self, inst: _Instance, data: bytes, addr: tuple[str, int]) -> None:
        pkt = parse_servo_packet(data)
        if pkt is None:
            inst.stats.rejected += 1
            logger.debug("instance %d: %d bytes from %s are no servo packet", inst.index,
                         len(data), addr)  # fmt: skip
            return
        if inst.peer is None:
            logger.info("instance %d: ArduPilot at %s:%d, %d Hz", inst.index, addr[0], addr[1],
                        pkt.frame_rate_hz)  # fmt: skip
        inst.peer, inst.last_seen = addr, self._wall()
        last = inst.pending.frame_count if inst.pending is not None else inst.last_count
        if last is not None and pkt.frame_count == last:
            inst.stats.repeats += 1
            if inst.pending is None and inst.reply:
                inst.sock.sendto(inst.reply, addr)
            return
        if last is not None and pkt.frame_count < last:
            inst.stats.resets += 1
            logger.info("instance %d: frame count went back to %d: SITL restarted, vehicle "
                        "reset", inst.index, pkt.frame_count)  # fmt: skip
            self.world.reset_vehicle(inst.index, inst.spawn_enu, self._yaw_enu)
            inst.v_prev = (0.0, 0.0, 0.0)
        elif last is not None:
            inst.stats.lost += pkt.frame_count - last - 1
        inst.pending = pkt

    def _maybe_step(self) -> int:
        now = self._wall()
        live = [i for i in self.instances if now - i.last_seen <= self.stale_s]
        if not live or any(i.pending is None for i in live):
            return 0
        rate = min(max(float(live[0].pending.frame_rate_hz), MIN_RATE_HZ), MAX_RATE_HZ)  # type: ignore[union-attr]
        if abs(1.0 / rate - self.world.dt) > 1e-12:
            self.world.set_rate(rate)
        for inst in live:
            pkt = inst.pending
            assert pkt is not None
            rpm = [pwm_to_rpm(pkt.pwm_us[m], self.model) for m in range(4)]
            self.world.set_motor_speeds(inst.index, rpm)
        self.world.step()
        self.time_s += self.world.dt
        for inst in live:
            assert inst.pending is not None and inst.peer is not None
            inst.last_count, inst.pending = inst.pending.frame_count, None
            inst.stats.frames += 1
            inst.reply = self._sensor_line(inst)
            inst.sock.sendto(inst.reply, inst.peer)
        return 1

    def _sensor_line(self, inst: _Instance) -> bytes:
        """The JSON reply: newline before and after, no spaces (ArduPilot's parser wants none)."""
        s = self.world.state(inst.index)
        dt = self.world.dt
        ax = (s.vx - inst.v_prev[0]) / dt
        ay = (s.vy - inst.v_prev[1]) / dt
        az = (s.vz - inst.v_prev[2]) / dt + GRAVITY_MPS2
        inst.v_prev = (s.vx, s.vy, s.vz)
        r = s.rot
        # Specific force: world (ENU) into the body (FLU) with R^T, then FRD.
        fb = (r[0] * ax + r[3] * ay + r[6] * az, r[1] * ax + r[4] * ay + r[7] * az,
              r[2] * ax + r[5] * ay + r[8] * az)  # fmt: skip
        ox, oy, oz = inst.spawn_enu
        roll, pitch, yaw = rot_enu_flu_to_euler_ned_frd(r)
        line = {
            "timestamp": self.time_s,
            "imu": {"gyro": flu_to_frd(s.p, s.q, s.r), "accel_body": flu_to_frd(*fb)},
            "position": enu_to_ned(s.x - ox, s.y - oy, s.z - oz),
            "velocity": enu_to_ned(s.vx, s.vy, s.vz),
            "attitude": (roll, pitch, yaw),
            "quaternion": quaternion_from_euler(roll, pitch, yaw),
        }
        return ("\n" + json.dumps(line, separators=(",", ":")) + "\n").encode()

    def close(self) -> None:
        """Close every socket (the world belongs to the caller)."""
        for inst in self.instances:
            inst.sock.close()
        self._selector.close()


def serve_fleet(
    vehicles: int, sysid_start: int, model: VehicleModel, spacing_m: float, host: str,
    base_port: int, stopping: Callable[[], bool], duration_s: float | None = None,
) -> float:  # fmt: skip
    """Serve `vehicles` vehicles (instances 0..n-1) until `stopping()`; the physics time [s].

    Spawn points follow the MAVLink fleet's (by system id), so both backends put
    vehicle k in the same place.
    """
    from sitl.fleet import spawn_point

    world = World(400.0)
    try:
        spawns = [
            spawn_point(sysid, spacing_m) for sysid in range(sysid_start, sysid_start + vehicles)
        ]
        server = ArduPilotJsonServer(world, model, spawns, host, base_port)
        try:
            logger.info(
                "%d %s vehicles up for ArduPilot JSON SITL on udp %s:%d..%d (stride %d)",
                vehicles, model.name, host, base_port, base_port + PORT_STRIDE * (vehicles - 1),
                PORT_STRIDE,
            )  # fmt: skip
            server.serve(stopping, duration_s)
            return server.time_s
        finally:
            server.close()
    finally:
        world.close()
