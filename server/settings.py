"""Typed settings: flags, ``SWARMLINK_*`` environment variables, an optional TOML file.

Every key, with its default, is documented in ``swarmlink.sample.toml``.
Defaults run with nothing configured.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from policies import CONTROLLER_HELP, CONTROLLERS


class Settings(BaseSettings):
    """Server configuration (see ``swarmlink.sample.toml`` for every key)."""

    model_config = SettingsConfigDict(env_prefix="SWARMLINK_", extra="forbid")

    host: str = Field("127.0.0.1", description="HTTP bind address.")
    port: int = Field(8765, ge=1, le=65535, description="HTTP port.")
    mavlink: list[str] = Field(
        default_factory=lambda: ["udpin:0.0.0.0:14540"],
        description="MAVLink connection strings (udpin:HOST:PORT, udpout:HOST:PORT).",
    )
    gcs_router: list[str] = Field(
        default_factory=list,
        description="Ground-station router endpoints, where a ground station sees the whole "
        "fleet and the server: udpin:HOST:PORT listens for ground stations that connect "
        "(MAVProxy --master udpout:HOST:PORT), udpout:HOST:PORT sends to one that listens "
        "(QGroundControl on 14550). Empty: no router.",
    )
    gcs_peer_timeout_s: float = Field(
        30.0,
        gt=0,
        allow_inf_nan=False,
        description="A ground station silent this long is no longer routed to [s, wall].",
    )
    signing_key: str | None = Field(
        None,
        description="MAVLink 2 signing key (64 hex digits, or a passphrase hashed as MAVProxy "
        "and the SITL's --signing-key do): the server signs what it sends and ignores "
        "unsigned or wrongly signed traffic. None: no signing.",
    )
    signing_key_file: Path | None = Field(
        None, description="A file holding the signing key (instead of signing_key)."
    )
    system_id: int = Field(250, ge=1, le=254, description="MAVLink system id of the server.")
    component_id: int = Field(
        191, ge=1, le=255, description="MAVLink component id (onboard computer)."
    )
    data_dir: Path = Field(Path("data"), description="Where the SQLite database and logs go.")
    database_url: str | None = Field(
        None, description="SQLAlchemy URL; default SQLite in data_dir."
    )
    control_hz: float = Field(10.0, gt=0, le=100, description="Setpoint rate [Hz, vehicle time].")
    telemetry_hz: float = Field(
        20.0, gt=0, le=100, description="LOCAL_POSITION_NED rate asked for [Hz]."
    )
    vehicle_timeout_s: float = Field(
        5.0, gt=0, description="Wall time without telemetry = lost [s]."
    )
    command_timeout_s: float = Field(
        1.0,
        gt=0,
        description="Wait for one COMMAND_ACK [s of wall time and of the vehicle's clock, "
        "whichever ends later].",
    )
    command_wait_max_s: float = Field(
        10.0, gt=0, description="Longest wait for one COMMAND_ACK whatever the clocks [s, wall]."
    )
    command_retries: int = Field(5, ge=1, description="Tries per command before giving up.")
    mission_timeout_s: float = Field(
        900.0, gt=0, description="Longest a mission may fly [s, vehicle time]."
    )
    bound_horizontal_m: float = Field(1000.0, gt=0, description="|x|, |y| limit for targets [m].")
    bound_alt_min_m: float = Field(2.0, ge=0, description="Lowest target altitude [m].")
    bound_alt_max_m: float = Field(120.0, gt=0, description="Highest target altitude [m].")
    plan_time_limit_s: float = Field(
        5.0,
        gt=0,
        allow_inf_nan=False,
        description="Allocator wall-time budget, and the most any plan request gets [s].",
    )
    replan_time_limit_s: float = Field(
        1.0,
        gt=0,
        allow_inf_nan=False,
        description="Allocator budget for a re-plan in flight (a vehicle lost, tasks added or "
        "cancelled) [s].",
    )
    plan_start_wait_s: float = Field(
        0.0,
        ge=0,
        allow_inf_nan=False,
        description="How long start-up waits for the planning workers to be ready (the fork "
        "server imports the allocators: seconds on a loaded machine) before serving [s]; until "
        "they are, plans run in a thread.",
    )
    plan_workers: int = Field(2, ge=1, le=64, description="Planning worker processes.")
    plan_nice: int = Field(
        10,
        ge=0,
        le=19,
        description="How many nice steps below the server the planning workers run: busy "
        "planners never take the CPU from the control tick and the HTTP API.",
    )
    plan_queue: int = Field(
        4, ge=0, description="Plan requests that may wait for a worker; beyond it, 429."
    )
    shutdown_action: Literal["land", "hold"] = Field(
        "land",
        description="What a server stopping mid-mission tells its flying vehicles: land where "
        "they are, or hold there (LOITER) for a ground station or a later resume.",
    )
    shutdown_wait_s: float = Field(
        20.0,
        ge=0,
        allow_inf_nan=False,
        description="How long a stopping server waits for the vehicles it told to land to "
        "report disarmed [s, wall]; a real vehicle goes on landing by itself.",
    )
    gcs_failsafe: bool = Field(
        True,
        description="Before flying a vehicle, arm its ground-station failsafe (FS_GCS_ENABLE, "
        "FS_GCS_TIMEOUT, SYSID_MYGCS = system_id) so that it returns and lands by itself if the "
        "server stops heartbeating; the previous values are restored on release. Off: for "
        "vehicles with their own policy.",
    )
    failsafe_action: Literal["rtl", "land"] = Field(
        "rtl", description="What a vehicle does when the server's heartbeat stops: RTL or LAND."
    )
    failsafe_timeout_s: float = Field(
        3.0,
        ge=2.0,
        le=120.0,
        allow_inf_nan=False,
        description="Seconds without the server's heartbeat before the failsafe acts [s, wall; "
        "written to FS_GCS_TIMEOUT in the vehicle's seconds, x its clock rate for a SITL "
        "running faster than real time, within ArduCopter's 2-120 s].",
    )
    survey_wait_s: float = Field(
        5.0,
        gt=0,
        allow_inf_nan=False,
        description="At start, how long to listen for the vehicles of an interrupted mission "
        "before recording what was found [s, wall].",
    )
    default_allocator: str = Field(
        "hungarian", description="Allocator used when a mission names none."
    )
    controller: str = Field(
        CONTROLLERS[0],
        description=f"Setpoint controller: {CONTROLLER_HELP}.",
    )
    near_miss_m: float = Field(
        1.5,
        gt=0,
        le=50,
        description="Two airborne vehicles closer than this count as a near-miss [m, centre to "
        "centre]; the PPO policy keeps its spacing by it (1.5 for quads, 0.3 for nano quads).",
    )
    safety_filter: bool = Field(
        True,
        description="Pass every set-point through the safety filter (policies.safety) before "
        "it is sent. Off only for evaluation rows: nothing then keeps vehicles apart but the "
        "controller.",
    )
    safety_margin_m: float | None = Field(
        None,
        ge=0,
        le=20,
        allow_inf_nan=False,
        description="Distance the safety filter keeps beyond near_miss_m [m]; default: a third "
        "of near_miss_m (0.5 m for quads).",
    )
    safety_latency_s: float = Field(
        0.05,
        ge=0,
        le=2,
        allow_inf_nan=False,
        description="Command delay the safety filter allows for on top of the telemetry period "
        "and each vehicle's telemetry age [s].",
    )
    require_token: bool = Field(
        True,
        description="Require a bearer token on every mutating endpoint (api_token, or one "
        "generated on first start into data_dir/api_token, owner-only, printed once). Off: "
        "anyone who reaches the port may submit, pause and abort.",
    )
    api_token: str | None = Field(None, min_length=16, description="The API token, if given.")
    open_reads: bool = Field(
        True,
        description="With require_token: reads (missions, vehicles, streams) need no token; "
        "off: they need it too (the health check stays open).",
    )
    max_body_bytes: int = Field(
        1_000_000, ge=1024, description="Largest request body the API reads [bytes]; beyond: 413."
    )
    max_vehicles: int = Field(100, ge=1, le=250, description="Most vehicles one mission may name.")
    max_tasks: int = Field(2000, ge=1, description="Most tasks one mission may hold.")
    tick_window: int = Field(
        2000, ge=10, description="Control ticks a mission's tick_ms figures summarise."
    )
    snapshot_s: float = Field(
        1.0,
        gt=0,
        allow_inf_nan=False,
        description="How often a flying mission's progress is written to the database [s, wall].",
    )
    tlog: bool = Field(True, description="Record inbound MAVLink to data_dir/tlogs/*.tlog.")
    tlog_max_mb: float = Field(
        100.0, gt=0, allow_inf_nan=False, description="Start a new .tlog past this size [MB]."
    )
    tlog_keep_days: float = Field(
        14.0, gt=0, allow_inf_nan=False, description="Delete .tlog files older than this [days]."
    )
    log_style: str = Field("plain", pattern="^(plain|json)$", description="Log line format.")

    @field_validator("controller")
    @classmethod
    def _known_controller(cls, value: str) -> str:
        if value not in CONTROLLERS:
            raise ValueError(f"unknown controller {value!r}; known: {', '.join(CONTROLLERS)}")
        return value

    @field_validator("mavlink", "gcs_router")
    @classmethod
    def _parseable(cls, value: list[str]) -> list[str]:
        from server.mavlink.link import Endpoint

        for text in value:
            Endpoint.parse(text)
        return value

    @model_validator(mode="after")
    def _one_signing_key(self) -> Settings:
        self.signing_bytes()
        return self

    def signing_bytes(self) -> bytes | None:
        """The 32-byte signing key, or None when signing is off."""
        from server.mavlink.signing import key_from_settings

        return key_from_settings(self.signing_key, self.signing_key_file)

    def resolved_database_url(self) -> str:
        """The database URL, defaulting to a SQLite file under ``data_dir``."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'swarmlink.db').resolve()}"


def load_settings(config: Path | None = None, **overrides: Any) -> Settings:
    """Settings from an optional TOML file, then the environment, then ``overrides``."""
    values: dict[str, Any] = {}
    if config is not None:
        with config.open("rb") as f:
            values.update(tomllib.load(f))
    values.update({k: v for k, v in overrides.items() if v is not None})
    return Settings(**values)
