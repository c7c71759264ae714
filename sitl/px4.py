"""The PX4 flavour of a simulated vehicle (``--autopilot px4``), PX4 v1.15-like.

The same physics, cascade and flight state machine (`sitl.copter`) fly it; this
module changes what a ground station sees and how the vehicle answers, as PX4 does:

* HEARTBEAT with MAV_AUTOPILOT_PX4 and PX4's custom mode (main mode in bits 16-23,
  sub mode in bits 24-31), from pymavlink's PX4 mode table (`mavutil.px4_map`).
  PX4 modes stand on the state machine's: MANUAL / ALTCTL / POSCTL on
  STABILIZE / ALT_HOLD / POSHOLD, AUTO.LOITER (Hold) on LOITER, AUTO.TAKEOFF on a
  take-off in LOITER, AUTO.MISSION on AUTO, AUTO.RTL on RTL, AUTO.LAND on LAND,
  OFFBOARD on GUIDED (and a DO_REPOSITION flies GUIDED to its point, shown as Hold).
* OFFBOARD as PX4 has it: refused unless set-points have streamed above 2 Hz for
  `OFFBOARD_WARMUP_S` (vehicle time); left for COM_OBL_RC_ACT's mode once none came
  for COM_OF_LOSS_T. Armed on the ground in OFFBOARD, a set-point that climbs takes
  off. Set-points outside OFFBOARD are only counted.
* MAV_CMD_NAV_TAKEOFF to param 7 (AMSL) or, when it is NaN, MIS_TAKEOFF_ALT above
  home, in AUTO.TAKEOFF, then Hold. DO_REPOSITION (altitude AMSL, NaN: keep) switches
  to Hold there. DO_SET_MODE takes PX4's main mode in param 2 and sub mode in param 3.
* The mission protocol as PX4 keeps it: no home item at sequence 0; item numbers in
  MISSION_CURRENT and MISSION_ITEM_REACHED are the uploaded ones; a finished mission
  switches to Hold.
* PX4 parameter names with PX4's defaults (`PARAMS`); those the flight code reads
  drive the state machine's own (MPC_XY_CRUISE its waypoint speed, MPC_ACC_HOR its
  acceleration, RTL_RETURN_ALT its RTL altitude, ...). Integers travel bytewise, as
  PX4 encodes them (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
* PX4's datalink-loss failsafe: once a ground station (or onboard controller) has
  heartbeated, none for COM_DL_LOSS_T takes NAV_DLL_ACT (0: off, PX4's default).
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import setpoints
from sitl.commands import FORCE_MAGIC, Command
from sitl.copter import LandedState, Mode, Result, Severity
from sitl.frames import Home, yaw_ned_to_enu
from sitl.mavlink_endpoint import Address, MavlinkEndpoint, Message
from sitl.mission import MissionItem, MissionStore
from sitl.params import PARAM_TYPE_INT32, PARAM_TYPE_REAL32, Param, ParamTable
from sitl.telemetry import CAPABILITIES
from sitl.vehicle import SimVehicle
from sitl.vehicle_link import VehicleLink, _param_id

logger = logging.getLogger(__name__)

M = mavlink2
I32, F32 = PARAM_TYPE_INT32, PARAM_TYPE_REAL32
PX4_MODES: dict[str, tuple[int, int, int]] = dict(mavutil.px4_map)
"""PX4 mode name -> (base_mode, main mode, sub mode), pymavlink's table."""
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
"""Reported as PX4 v1.15.0 official, the behaviour emulated."""
PX4_CAPABILITIES = CAPABILITIES | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
OFFBOARD_MIN_HZ = 2.0
"""Set-points must stream faster than this for OFFBOARD to be available."""
OFFBOARD_WARMUP_S = 0.5
"""...and for this long [s, vehicle time] (PX4 asks for "a while")."""
TAKEOFF_CLIMB_M = 1.0
"""Height of the take-off a climbing velocity set-point starts in OFFBOARD on the ground [m]."""

TO_INTERNAL: dict[str, Mode] = {
    "MANUAL": Mode.STABILIZE, "STABILIZED": Mode.STABILIZE, "ALTCTL": Mode.ALT_HOLD,
    "POSCTL": Mode.POSHOLD, "LOITER": Mode.LOITER, "MISSION": Mode.AUTO, "RTL": Mode.RTL,
    "LAND": Mode.LAND, "OFFBOARD": Mode.GUIDED,
}  # fmt: skip
"""PX4 mode -> the state machine's mode that flies it (TAKEOFF is a take-off in LOITER)."""
FROM_INTERNAL: dict[Mode, str] = {
    Mode.STABILIZE: "MANUAL", Mode.ALT_HOLD: "ALTCTL", Mode.POSHOLD: "POSCTL",
    Mode.LOITER: "LOITER", Mode.BRAKE: "LOITER", Mode.AUTO: "MISSION", Mode.RTL: "RTL",
    Mode.SMART_RTL: "RTL", Mode.LAND: "LAND", Mode.GUIDED: "OFFBOARD",
}  # fmt: skip
OBL_ACTIONS: dict[int, str | None] = {0: "POSCTL", 1: "ALTCTL", 2: "MANUAL", 3: "RTL",
                                      4: "LAND", 5: "LOITER", 6: None, 7: None}  # fmt: skip
"""COM_OBL_RC_ACT -> the mode taken when offboard set-points stop (None: disarm)."""
DLL_TO_FS_GCS = {0: 0, 1: 7, 2: 1, 3: 5, 5: 5, 6: 5}
"""NAV_DLL_ACT -> the state machine's FS_GCS_ENABLE (hold -> BRAKE, RTL, land; terminate
and lockdown are flown as a landing)."""


@dataclass(frozen=True)
class Px4Param:
    """One PX4 parameter: its default and, where the flight code uses it, what it drives."""

    name: str
    default: float
    param_type: int = F32
    low: float = -math.inf
    high: float = math.inf
    internal: str | None = None
    """The state machine's parameter it sets (ArduCopter's name), if any."""
    to_internal: Callable[[float], float] = float
    read_only: bool = False


def _cm(v: float) -> float:
    return v * 100.0


PARAMS: tuple[Px4Param, ...] = (
    Px4Param("MAV_SYS_ID", 1, I32, 1, 250, read_only=True),
    Px4Param("MAV_COMP_ID", 1, I32, 1, 250, read_only=True),
    Px4Param("MAV_TYPE", M.MAV_TYPE_QUADROTOR, I32, read_only=True),
    Px4Param("SYS_AUTOSTART", 10015, I32, read_only=True),
    Px4Param("MPC_XY_VEL_MAX", 12.0, F32, 0.0, 20.0),
    Px4Param("MPC_XY_CRUISE", 5.0, F32, 0.2, 20.0, "WPNAV_SPEED", _cm),
    Px4Param("MPC_ACC_HOR", 3.0, F32, 2.0, 15.0, "WPNAV_ACCEL", _cm),
    Px4Param("MPC_ACC_HOR_MAX", 5.0, F32, 2.0, 15.0),
    Px4Param("MPC_Z_VEL_MAX_UP", 3.0, F32, 0.5, 8.0),
    Px4Param("MPC_Z_VEL_MAX_DN", 1.5, F32, 0.5, 4.0, "WPNAV_SPEED_DN", _cm),
    Px4Param("MPC_TKO_SPEED", 1.5, F32, 1.0, 5.0, "WPNAV_SPEED_UP", _cm),
    Px4Param("MPC_LAND_SPEED", 0.7, F32, 0.6, 4.0, "LAND_SPEED", _cm),
    Px4Param("MIS_TAKEOFF_ALT", 2.5, F32, 0.0, 500.0),
    Px4Param("NAV_ACC_RAD", 2.0, F32, 0.05, 200.0, "WPNAV_RADIUS", _cm),
    Px4Param("NAV_DLL_ACT", 0, I32, 0, 6, "FS_GCS_ENABLE", lambda v: DLL_TO_FS_GCS.get(int(v), 5)),
    Px4Param("COM_DL_LOSS_T", 10, I32, 5, 300, "FS_GCS_TIMEOUT"),
    Px4Param("NAV_RCL_ACT", 2, I32, 0, 6),
    Px4Param("COM_OF_LOSS_T", 1.0, F32, 0.0, 60.0),
    Px4Param("COM_OBL_RC_ACT", 0, I32, 0, 7),
    Px4Param("COM_DISARM_LAND", 2.0, F32, -1.0, 20.0),
    Px4Param("COM_DISARM_PRFLT", 10.0, F32, -1.0, 20.0, "DISARM_DELAY", lambda v: max(v, 0.0)),
    Px4Param("COM_RC_IN_MODE", 4, I32, 0, 4),
    Px4Param("RTL_RETURN_ALT", 60.0, F32, 0.0, 150.0, "RTL_ALT", _cm),
    Px4Param("RTL_DESCEND_ALT", 30.0, F32, 2.0, 100.0),
    Px4Param("RTL_LAND_DELAY", 0.0, F32, -1.0, 300.0, "RTL_LOIT_TIME",
             lambda v: 1e3 * v if v >= 0 else 3.6e9),
    Px4Param("GF_ACTION", 2, I32, 0, 5),
    Px4Param("GF_MAX_HOR_DIST", 0.0, F32, 0.0, 10000.0),
    Px4Param("GF_MAX_VER_DIST", 0.0, F32, 0.0, 10000.0),
    Px4Param("BAT1_N_CELLS", 4, I32, 1, 16),
    Px4Param("CBRK_SUPPLY_CHK", 0, I32, 0, 894281),
)  # fmt: skip
"""PX4's names and defaults (v1.15, multicopter) of what exists here."""


def bytewise(value: float, param_type: int) -> float:
    """An integer parameter as PX4 puts it in PARAM_VALUE: its bytes read as a float."""
    if param_type != I32:
        return value
    return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])


def from_bytewise(value: float, param_type: int) -> float:
    """The integer a bytewise PARAM_SET carries (its float field's bytes)."""
    if param_type != I32:
        return value
    return float(struct.unpack("<i", struct.pack("<f", value))[0])


class Px4Params:
    """The PX4 parameter table of one vehicle, over its state machine's own table.

    Looks like `ParamTable` to the link (len, items, lookup, set, []); setting a
    parameter the flight code reads also sets the internal one it drives.
    """

    def __init__(self, sysid: int, internal: ParamTable) -> None:
        self.internal = internal
        self.specs = {p.name: p for p in PARAMS}
        self.values: dict[str, float] = {p.name: float(p.default) for p in PARAMS}
        self.values["MAV_SYS_ID"] = float(sysid)
        self._order = [p.name for p in PARAMS]
        for spec in PARAMS:
            self._drive(spec)

    def __len__(self) -> int:
        return len(self._order)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def _param(self, name: str) -> Param:
        spec = self.specs[name]
        return Param(name, self.values[name], spec.param_type, spec.low, spec.high,
                     spec.read_only, float(spec.default))  # fmt: skip

    def items(self) -> list[Param]:
        """Every parameter in index order."""
        return [self._param(name) for name in self._order]

    def lookup(self, name: str = "", index: int = -1) -> tuple[int, Param] | None:
        """A parameter by `index` if it is >= 0, else by `name`; None if unknown."""
        if index >= 0:
            return (index, self._param(self._order[index])) if index < len(self._order) else None
        if name not in self.specs:
            return None
        return (self._order.index(name), self._param(name))

    def set(self, name: str, value: float, persist: bool = True) -> Param | None:
        """Set `name` (clipped, integers rounded); None if unknown, unchanged if read-only."""
        spec = self.specs.get(name)
        if spec is None:
            return None
        if spec.read_only or not math.isfinite(value):
            return self._param(name)
        value = min(max(value, spec.low), spec.high)
        self.values[name] = float(round(value)) if spec.param_type == I32 else value
        self._drive(spec)
        return self._param(name)

    def _drive(self, spec: Px4Param) -> None:
        if spec.internal is not None:
            self.internal.set(spec.internal, spec.to_internal(self.values[spec.name]),
                              persist=False)  # fmt: skip


_NO_HOME = MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)
"""Stands in for ArduPilot's home slot in the mission runner's view (never flown)."""


class Px4MissionStore(MissionStore):
    """PX4's mission lists: the mission has no home item; sequence 0 is the first item.

    `items` (what the AUTO runner reads) keeps ArduPilot's layout, a placeholder first,
    so the runner's item k is the protocol's item k - 1.
    """

    def items(self, mission_type: int) -> list[MissionItem]:
        stored = self.lists[mission_type]
        return [_NO_HOME, *stored] if mission_type == M.MAV_MISSION_TYPE_MISSION else stored

    def count(self, mission_type: int) -> int:
        return len(self.lists[mission_type])

    def item(self, mission_type: int, seq: int, home: MissionItem) -> MissionItem | None:
        items = self.lists[mission_type]
        return items[seq] if 0 <= seq < len(items) else None


class Px4Link(VehicleLink):
    """Serves one vehicle as PX4 does (see the module's docstring)."""

    mission_offset = 1
    reached_text = False

    def __init__(
        self, vehicle: SimVehicle, endpoint: MavlinkEndpoint, home: Home, now: Callable[[], float]
    ) -> None:
        super().__init__(vehicle, endpoint, home, now)
        self.params: Px4Params = Px4Params(vehicle.sysid, vehicle.params)  # type: ignore[assignment]
        self.repositioning = False
        """Flying a DO_REPOSITION in GUIDED (shown as Hold), not OFFBOARD."""
        self._setpoints: list[float] = []
        """Vehicle times of the latest set-points (for OFFBOARD's availability)."""
        self._last_setpoint = -math.inf
        vehicle.copter.set_mode(Mode.LOITER, "boot")  # PX4 starts in Hold
        tel = self.telemetry
        tel.builders[M.MAVLINK_MSG_ID_HEARTBEAT] = self._heartbeat
        tel.builders[M.MAVLINK_MSG_ID_AUTOPILOT_VERSION] = self._autopilot_version
        tel.builders[M.MAVLINK_MSG_ID_MISSION_CURRENT] = self._mission_current
        table = self.commands.table
        table[M.MAV_CMD_NAV_TAKEOFF] = self._takeoff
        table[M.MAV_CMD_DO_SET_MODE] = self._do_set_mode
        table[M.MAV_CMD_DO_REPOSITION] = self._reposition
        table[M.MAV_CMD_NAV_LOITER_UNLIM] = lambda _c: self.set_px4_mode("LOITER")
        table[M.MAV_CMD_MISSION_START] = self._mission_start
        table[M.MAV_CMD_DO_SET_MISSION_CURRENT] = self._set_mission_current
        table[M.MAV_CMD_COMPONENT_ARM_DISARM] = self._arm_disarm

    def mission_store(self) -> MissionStore:
        return Px4MissionStore()

    # --- modes -------------------------------------------------------------------------

    def px4_mode(self) -> str:
        """The PX4 mode the vehicle is in (a key of `PX4_MODES`)."""
        c = self.vehicle.copter
        if c.mode is Mode.GUIDED and self.repositioning:
            return "LOITER"
        if c.mode is Mode.LOITER and c.landed is LandedState.TAKEOFF:
            return "TAKEOFF"
        return FROM_INTERNAL.get(c.mode, "LOITER")

    def offboard_available(self) -> bool:
        """Set-points streamed above OFFBOARD_MIN_HZ for OFFBOARD_WARMUP_S, the latest fresh."""
        now, times = self.now(), self._setpoints
        if not times or now - times[-1] > 1.0 / OFFBOARD_MIN_HZ:
            return False
        since = now - OFFBOARD_WARMUP_S
        if times[0] > since:
            return False  # not streaming for long enough yet
        recent = [t for t in times if t >= since]
        gaps = [b - a for a, b in zip(times, times[1:], strict=False) if b >= since]
        return len(recent) >= 2 and max(gaps, default=math.inf) < 1.0 / OFFBOARD_MIN_HZ

    def set_px4_mode(self, name: str, reason: str = "command") -> Result:
        """Switch to PX4 mode `name` (a key of `PX4_MODES`)."""
        c = self.vehicle.copter
        if name == "TAKEOFF":
            return self._start_takeoff(self.params["MIS_TAKEOFF_ALT"])
        mode = TO_INTERNAL.get(name)
        if mode is None:
            c.say(Severity.WARNING, f"Switching to {name} is not supported")
            return Result.UNSUPPORTED
        if name == "OFFBOARD" and not self.offboard_available():
            c.say(Severity.WARNING, "Switching to Offboard is currently not available")
            return Result.TEMPORARILY_REJECTED
        if name == "MISSION" and self.px4_mode() == "MISSION":
            return Result.ACCEPTED
        if c.mode is mode and name != "OFFBOARD":
            self.repositioning = False if mode is Mode.GUIDED else self.repositioning
            return Result.ACCEPTED
        result = c.set_mode(mode, reason) if c.mode is not mode else Result.ACCEPTED
        if result is Result.ACCEPTED:
            self.repositioning = False
        return result

    def _on_set_mode(self, msg: Message, addr: Address) -> None:
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = Result.DENIED
        else:
            result = self._custom(msg.custom_mode >> 16 & 0xFF, msg.custom_mode >> 24 & 0xFF)
        self._ack(M.MAVLINK_MSG_ID_SET_MODE, result, msg, addr)

    def _custom(self, main: int, sub: int) -> Result:
        for name, (_base, m, s) in PX4_MODES.items():
            if m == main and (s == sub or main != mavutil.PX4_CUSTOM_MAIN_MODE_AUTO):
                return self.set_px4_mode(name)
        self.vehicle.copter.say(Severity.WARNING, f"Unknown PX4 mode {main}.{sub}")
        return Result.DENIED

    def _do_set_mode(self, cmd: Command) -> Result:
        if not int(cmd.params[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Result.DENIED
        return self._custom(int(cmd.params[1]), int(cmd.params[2]))

    # --- commands ----------------------------------------------------------------------

    def _arm_disarm(self, cmd: Command) -> Result:
        c = self.vehicle.copter
        if cmd.params[0] >= 0.5 and c.mode is Mode.GUIDED and not self.repositioning:
            if not self.offboard_available():
                c.say(Severity.WARNING, "Arming denied: no offboard set-points")
                return Result.DENIED
        force = math.isfinite(cmd.params[1]) and round(cmd.params[1]) == FORCE_MAGIC
        return c.arm(force=force) if cmd.params[0] >= 0.5 else c.disarm(force=force)

    def _takeoff(self, cmd: Command) -> Result:
        alt = cmd.params[6]
        if math.isfinite(alt):
            home_amsl = self.home.alt_m + self.vehicle.copter.home_enu[2]
            height = alt - home_amsl
        else:
            height = self.params["MIS_TAKEOFF_ALT"]
        return self._start_takeoff(height)

    def _start_takeoff(self, height: float) -> Result:
        """AUTO.TAKEOFF: climb to `height` above home in LOITER, then Hold."""
        c = self.vehicle.copter
        if not c.armed:
            c.say(Severity.WARNING, "Takeoff denied: disarmed")
            return Result.DENIED
        if c.landed is not LandedState.ON_GROUND:
            return Result.ACCEPTED if c.mode is Mode.LOITER else self.set_px4_mode("LOITER")
        if c.mode is not Mode.LOITER and c.set_mode(Mode.LOITER, "takeoff") is not Result.ACCEPTED:
            return Result.FAILED
        self.repositioning = False
        return c.takeoff(max(height, 0.5))

    def _reposition(self, cmd: Command) -> Result:
        c = self.vehicle.copter
        if not (c.armed and c.flying):
            c.say(Severity.WARNING, "Reposition denied: not flying")
            return Result.DENIED
        p = list(cmd.params)
        if not (math.isfinite(p[4]) and math.isfinite(p[5])):
            p[4] = p[5] = 0.0  # NaN: here
        if not math.isfinite(p[6]):
            p[6] = float("nan")
        point = self.commands.location(Command(cmd.command, tuple(p), cmd.frame),  # type: ignore[arg-type]
                                       absolute_long=True)  # fmt: skip
        if point is None:
            return Result.DENIED
        if c.mode is not Mode.GUIDED and c.set_mode(Mode.GUIDED, "reposition") != Result.ACCEPTED:
            return Result.FAILED
        self.repositioning = True
        yaw = p[3]
        yaw_enu = yaw_ned_to_enu(math.radians(yaw)) if math.isfinite(yaw) else None
        if math.isfinite(p[0]) and p[0] > 0.0:
            c.speed_xy = min(p[0], self.vehicle.model.limits.max_speed_xy_mps)
        return Result.ACCEPTED if c.goto(point, yaw_enu) else Result.FAILED

    def _mission_start(self, cmd: Command) -> Result:
        first = int(cmd.params[0]) if math.isfinite(cmd.params[0]) else 0
        if first > 0:
            self.auto.set_current(first + self.mission_offset)
        return self.set_px4_mode("MISSION")

    def _set_mission_current(self, cmd: Command) -> Result:
        ok = self.auto.set_current(int(cmd.params[0]) + self.mission_offset)
        return Result.ACCEPTED if ok else Result.DENIED

    # --- set-points --------------------------------------------------------------------

    def _follow(self, target: setpoints.Target | None) -> None:
        if target is None:
            return
        now = self.now()
        self._setpoints = [t for t in self._setpoints if t >= now - 2.0][-64:] + [now]
        self._last_setpoint = now
        c = self.vehicle.copter
        if c.mode is not Mode.GUIDED or self.repositioning or not c.armed:
            return
        if c.landed is LandedState.ON_GROUND:
            climb = target.velocity is not None and target.velocity[2] > 0.1 and (
                target.position is None)  # fmt: skip
            if target.position is not None and target.position[2] > c.state.z + 0.3:
                c.start_takeoff(target.position[2] - c.home_enu[2])
            elif climb:
                c.start_takeoff(c.height_m + TAKEOFF_CLIMB_M)
            return
        c.set_guided_target(target)

    # --- every step --------------------------------------------------------------------

    def service(self, now: float) -> None:
        c = self.vehicle.copter
        if c.mode is not Mode.GUIDED:
            self.repositioning = False
        elif not self.repositioning and c.armed:
            if now - self._last_setpoint > self.params["COM_OF_LOSS_T"]:
                self._offboard_lost()
        auto = self.auto
        if c.mode is Mode.AUTO and auto.state == M.MISSION_STATE_COMPLETE and c.flying:
            c.say(Severity.INFO, "Mission finished, loitering")
            c.set_mode(Mode.LOITER, "mission finished")
        super().service(now)

    def _offboard_lost(self) -> None:
        """No set-point for COM_OF_LOSS_T in OFFBOARD: COM_OBL_RC_ACT's mode."""
        copter = self.vehicle.copter
        action = OBL_ACTIONS.get(round(self.params["COM_OBL_RC_ACT"]), "LOITER")
        copter.say(Severity.CRITICAL, "Failsafe: offboard signal lost")
        if action is None or copter.landed is LandedState.ON_GROUND:
            copter.disarm(force=True)
            return
        if self.set_px4_mode(action, "offboard lost") is not Result.ACCEPTED:
            copter.set_mode(Mode.LOITER, "offboard lost")

    def _on_heartbeat(self, msg: Message, _addr: Address) -> None:
        """Any ground station's or onboard controller's heartbeat keeps the datalink up."""
        fs = self.vehicle.copter.failsafe
        if fs is not None and msg.type in (M.MAV_TYPE_GCS, M.MAV_TYPE_ONBOARD_CONTROLLER):
            fs.heartbeat(msg.get_srcSystem(), msg.get_srcSystem(), self.now())

    # --- parameters: integers travel bytewise -------------------------------------------

    def _param_value(self, index: int, param: Param) -> Message:
        return self.endpoint.mav.param_value_encode(
            param.name.encode(), bytewise(param.value, param.param_type), param.param_type,
            len(self.params), index,
        )  # fmt: skip

    def _on_param_set(self, msg: Message, _addr: Address) -> None:
        found = self.params.lookup(_param_id(msg.param_id))
        if found is None:
            return
        value = from_bytewise(msg.param_value, found[1].param_type)
        self.params.set(found[1].name, value)
        found = self.params.lookup(found[1].name)
        if found is not None:
            self.endpoint.send(self._param_value(*found))

    # --- telemetry ---------------------------------------------------------------------

    def _heartbeat(self, _boot_ms: int = 0) -> Message:
        """HEARTBEAT as PX4 sends it: MAV_AUTOPILOT_PX4 and its custom mode."""
        c = self.vehicle.copter
        base, main, sub = PX4_MODES[self.px4_mode()]
        if c.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return self.endpoint.mav.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, (main << 16) | (sub << 24),
            self.telemetry.system_status(),
        )  # fmt: skip

    def _autopilot_version(self, _boot_ms: int = 0) -> Message:
        return self.endpoint.mav.autopilot_version_encode(
            PX4_CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            self.vehicle.sysid,
        )  # fmt: skip

    def _mission_current(self, _boot_ms: int = 0) -> Message:
        auto = self.auto
        seq = max(auto.current - self.mission_offset, 0)
        return self.endpoint.mav.mission_current_encode(seq, self.missions.count(
            M.MAV_MISSION_TYPE_MISSION), auto.state, 0)  # fmt: skip
