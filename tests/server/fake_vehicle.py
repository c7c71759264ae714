"""A loopback MAVLink vehicle for server tests: point-mass kinematics, ArduCopter-like replies.

It stands in for the SITL where physics is beside the point of a test. Fault
knobs: ``drop_share`` drops that share of outgoing packets, ``silent`` stops
all output (a lost vehicle), ``refuse_arm`` answers arming with DENIED,
``ack_delay_s`` holds back the ACK of a command (by MAV_CMD) for that many
seconds of wall time, ``foreign_acks`` first answers every command as if to
another peer (ACCEPTED, addressed to a ground station), ``silent_after_land`` goes
silent once it has acknowledged a LAND (a vehicle lost after its last task),
``params`` holds the few parameters it answers PARAM_REQUEST_READ / PARAM_SET for
(ArduCopter's failsafe defaults; ``param_sets`` records each set; ``limits`` the WPNAV
limits the safety filter reads). Like the SITL, it
sends to the server and to every other address that has sent it a packet (a few at
most: a ground-station router's socket). Like ArduCopter, a
take-off when not on the ground is TEMPORARILY_REJECTED, and every ACK is
addressed to the system and component that sent the command.
"""

from __future__ import annotations

import math
import random
import socket
import threading
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

GUIDED = mavlink2.COPTER_MODE_GUIDED
LOITER = mavlink2.COPTER_MODE_LOITER
LAND = mavlink2.COPTER_MODE_LAND
MAX_PEERS = 4


class FakeVehicle(threading.Thread):
    """One vehicle on its own UDP socket, streaming to ``server`` (host, port)."""

    def __init__(
        self,
        sysid: int,
        server: tuple[str, int],
        start_enu: tuple[float, float, float],
        time_scale: float = 10.0,
        seed: int = 0,
    ) -> None:
        super().__init__(daemon=True)
        self.sysid = sysid
        self.server = server
        self.pos = list(start_enu)
        self.vel = [0.0, 0.0, 0.0]
        self.cmd_vel = [0.0, 0.0, 0.0]
        self.mode, self.armed, self.phase = 0, False, "ground"
        self.takeoff_alt = 0.0
        self.time_scale = time_scale
        self.sim_s = 0.0
        self.drop_share, self.silent, self.refuse_arm = 0.0, False, False
        self.ack_delay_s: dict[int, float] = {}
        self.foreign_acks = False
        self.silent_after_land = False
        self.params: dict[str, float] = {
            "SYSID_MYGCS": 255.0, "FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0,
        }  # fmt: skip
        self.limits: dict[str, float] = {"WPNAV_ACCEL": 250.0, "WPNAV_SPEED": 1000.0}
        """Read-only parameters: the WPNAV limits the server reads for its safety filter."""
        self.param_sets: list[tuple[str, float]] = []
        self.clip: dict[str, float] = {}
        """Parameters the vehicle keeps at this value whatever is set (a refused PARAM_SET)."""
        self.commands: list[int] = []
        """MAV_CMD of every COMMAND_LONG received, in order."""
        self._later: list[tuple[float, mavlink2.MAVLink_message]] = []
        self.received: list[str] = []
        self.rng = random.Random(seed)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.peers: list[tuple[str, int]] = []
        """Addresses other than the server's that sent it a packet (at most MAX_PEERS)."""
        self._halt = threading.Event()

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=2)
        self.sock.close()

    def run(self) -> None:
        """Steps of 10 ms of vehicle time, paced to ``time_scale`` times the wall clock."""
        dt, next_hb, next_pos = 0.01, 0.0, 0.0
        wall = time.monotonic()
        while not self._halt.is_set():
            while self._poll():
                pass
            self._send_due()
            due = int((time.monotonic() - wall) * self.time_scale / dt)
            if due == 0:
                time.sleep(0.002)
                continue
            wall += due * dt / self.time_scale
            for _ in range(min(due, 20)):  # a late thread catches up a little, not forever
                self._step(dt)
                if self.sim_s >= next_hb:
                    next_hb += 1.0
                    self._heartbeat()
                if self.sim_s >= next_pos:
                    next_pos += 0.05
                    self._position()
                self.sim_s += dt

    def _send(self, msg: mavlink2.MAVLink_message) -> None:
        if self.silent or self.rng.random() < self.drop_share:
            return
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        for peer in (self.server, *self.peers):
            self.sock.sendto(buf, peer)

    def _heartbeat(self) -> None:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        )
        self._send(
            self.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_QUADROTOR,
                mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base,
                self.mode,
                4,
            )
        )

    def _position(self) -> None:
        e, n, u = self.pos
        ve, vn, vu = self.vel
        self._send(
            self.mav.local_position_ned_encode(int(self.sim_s * 1000), n, e, -u, vn, ve, -vu)
        )

    def _poll(self) -> bool:
        """Handle one datagram if one is waiting; False when none is."""
        try:
            data, addr = self.sock.recvfrom(4096)
        except (BlockingIOError, TimeoutError, OSError):
            return False
        if addr != self.server and addr not in self.peers and len(self.peers) < MAX_PEERS:
            self.peers.append(addr)
        for msg in self.parser.parse_buffer(data) or []:
            kind = msg.get_type()
            self.received.append(kind)
            if kind == "COMMAND_LONG" and msg.target_system == self.sysid:
                self._command(msg)
            elif kind in ("PARAM_REQUEST_READ", "PARAM_SET") and msg.target_system == self.sysid:
                self._param(msg)
            elif kind == "SET_POSITION_TARGET_LOCAL_NED" and msg.target_system == self.sysid:
                if self.mode == GUIDED and self.phase == "air":
                    self.cmd_vel = [msg.vy, msg.vx, -msg.vz]
        return True

    def _param(self, msg: mavlink2.MAVLink_message) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
        if name in self.limits and msg.get_type() == "PARAM_REQUEST_READ":
            names = [*self.params, *self.limits]
            self._send(self.mav.param_value_encode(
                name.encode(), self.limits[name], mavlink2.MAV_PARAM_TYPE_REAL32, len(names),
                names.index(name)))
            return
        if name not in self.params:
            return
        if msg.get_type() == "PARAM_SET":
            self.params[name] = self.clip.get(name, float(msg.param_value))
            self.param_sets.append((name, float(msg.param_value)))
        names = list(self.params)
        self._send(
            self.mav.param_value_encode(
                name.encode(), self.params[name], mavlink2.MAV_PARAM_TYPE_REAL32,
                len(names), names.index(name),
            )
        )  # fmt: skip

    def _send_due(self) -> None:
        now = time.monotonic()
        for item in [x for x in self._later if x[0] <= now]:
            self._later.remove(item)
            self._send(item[1])

    def _command(self, msg: mavlink2.MAVLink_message) -> None:
        self.commands.append(msg.command)
        if self.foreign_acks:
            self._send(
                self.mav.command_ack_encode(
                    msg.command, mavlink2.MAV_RESULT_ACCEPTED, 0, 0, 255, 190
                )
            )
        ok, result = True, mavlink2.MAV_RESULT_ACCEPTED
        if msg.command == mavlink2.MAV_CMD_DO_SET_MODE:
            self.mode = int(msg.param2)
        elif msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            ok = not self.refuse_arm
            self.armed = ok and msg.param1 == 1
        elif msg.command == mavlink2.MAV_CMD_NAV_TAKEOFF:
            ok = self.armed and self.mode == GUIDED
            if ok and self.phase != "ground":
                result = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
            elif ok:
                self.phase, self.takeoff_alt = "takeoff", msg.param7
        elif msg.command == mavlink2.MAV_CMD_NAV_LAND:
            self.mode, self.phase = LAND, "landing"
        if not ok:
            result = mavlink2.MAV_RESULT_DENIED
        ack = self.mav.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        delay = self.ack_delay_s.get(msg.command, 0.0)
        if delay > 0:
            self._later.append((time.monotonic() + delay, ack))
        else:
            self._send(ack)
        if msg.command == mavlink2.MAV_CMD_NAV_LAND and self.silent_after_land:
            self.silent = True

    def _step(self, dt: float) -> None:
        if self.phase == "takeoff":
            self.vel = [0.0, 0.0, 2.0]
            if self.pos[2] >= self.takeoff_alt:
                self.phase, self.vel = "air", [0.0, 0.0, 0.0]
        elif self.phase == "air":
            want = self.cmd_vel if self.mode == GUIDED else [0.0, 0.0, 0.0]  # LOITER: hold
            self.vel = [v + (c - v) * min(1.0, 4 * dt) for v, c in zip(self.vel, want, strict=True)]
        elif self.phase == "landing":
            self.vel = [0.0, 0.0, -1.5]
            if self.pos[2] <= 0.0:
                self.pos[2], self.vel, self.phase, self.armed = (
                    0.0,
                    [0.0, 0.0, 0.0],
                    "ground",
                    False,
                )
        self.pos = [p + v * dt for p, v in zip(self.pos, self.vel, strict=True)]

    def distance_to(self, point: tuple[float, float, float]) -> float:
        return math.dist(self.pos, point)
