"""The enumerations a vehicle speaks in: flight modes, command results, landed states.

Every number comes from pymavlink's generated enums, so the HEARTBEAT's
custom_mode, a COMMAND_ACK's result and EXTENDED_SYS_STATE's landed state
are ArduCopter's own.
"""

from __future__ import annotations

from enum import IntEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


class Mode(IntEnum):
    """ArduCopter flight modes (HEARTBEAT custom_mode numbers) that are emulated."""

    STABILIZE = mavlink2.COPTER_MODE_STABILIZE
    ALT_HOLD = mavlink2.COPTER_MODE_ALT_HOLD
    AUTO = mavlink2.COPTER_MODE_AUTO
    GUIDED = mavlink2.COPTER_MODE_GUIDED
    LOITER = mavlink2.COPTER_MODE_LOITER
    RTL = mavlink2.COPTER_MODE_RTL
    LAND = mavlink2.COPTER_MODE_LAND
    POSHOLD = mavlink2.COPTER_MODE_POSHOLD
    BRAKE = mavlink2.COPTER_MODE_BRAKE
    SMART_RTL = mavlink2.COPTER_MODE_SMART_RTL


ARMABLE_MODES = frozenset({Mode.STABILIZE, Mode.ALT_HOLD, Mode.GUIDED, Mode.LOITER, Mode.POSHOLD})
"""Modes ArduCopter arms in (AUTO, RTL, SMART_RTL, LAND and BRAKE refuse arming)."""
POSITION_MODES = frozenset(Mode) - {Mode.STABILIZE, Mode.ALT_HOLD}
"""Modes that need a position estimate (always available in the simulator)."""


class Result(IntEnum):
    """Outcome of a command, numbered as MAV_RESULT."""

    ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = mavlink2.MAV_RESULT_DENIED
    UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
    FAILED = mavlink2.MAV_RESULT_FAILED


class LandedState(IntEnum):
    """Landed state, numbered as MAV_LANDED_STATE."""

    ON_GROUND = mavlink2.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink2.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mavlink2.MAV_LANDED_STATE_TAKEOFF
    LANDING = mavlink2.MAV_LANDED_STATE_LANDING


class Severity(IntEnum):
    """STATUSTEXT severities, numbered as MAV_SEVERITY."""

    EMERGENCY = mavlink2.MAV_SEVERITY_EMERGENCY
    CRITICAL = mavlink2.MAV_SEVERITY_CRITICAL
    WARNING = mavlink2.MAV_SEVERITY_WARNING
    NOTICE = mavlink2.MAV_SEVERITY_NOTICE
    INFO = mavlink2.MAV_SEVERITY_INFO
