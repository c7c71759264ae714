"""Persistence of missions, plans, events and results (SQLite by default, or PostgreSQL).

Each submission is stored in one transaction together with its plan, so a
rejected or failed submission leaves nothing half-stored. Missions that were
flying when the server stopped are marked ``interrupted`` at the next start:
nothing a client submitted is lost. SQLite runs in WAL mode (readers never wait
for the writer thread), and the schema's version is recorded in the database
and checked at start: a database from another version is refused, not misread.
PostgreSQL takes a ``postgresql+psycopg://user:password@host:port/dbname`` URL (the
``postgres`` extra installs the driver). A URL that cannot be used (unknown
dialect, driver missing, host unreachable) fails at start with an error naming
it, its password masked; connecting waits at most ``CONNECT_TIMEOUT_S``.
"""

from __future__ import annotations

import datetime as dt
import json
import re
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    DateTime,
    Dialect,
    Engine,
    Float,
    ForeignKey,
    Integer,
    String,
    TypeDecorator,
    create_engine,
    event,
    make_url,
    select,
)
from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, sessionmaker

SCHEMA_VERSION = 1
"""Version of the tables below; bump it (and migrate) on any change to them."""


CONNECT_TIMEOUT_S = 10
"""Longest wait for a database server to answer a connection [s]."""


class SchemaError(RuntimeError):
    """The database was written by a server with another schema version."""


class DatabaseUnavailable(RuntimeError):
    """The database URL cannot be used: bad form, unknown dialect, no driver, no server."""


class Base(DeclarativeBase):
    pass


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class UtcDateTime(TypeDecorator[dt.datetime]):
    """A UTC time, read back aware on every backend.

    SQLite keeps no offset (reads come back naive), PostgreSQL answers in the
    session's time zone: both are turned into UTC so the API says the same.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        return None if value is None else value.astimezone(dt.UTC)

    def process_result_value(
        self, value: dt.datetime | None, dialect: Dialect
    ) -> dt.datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


class ClientText(TypeDecorator[str]):
    """A string a client chose (names, ids): PostgreSQL's text cannot hold NUL.

    On PostgreSQL a NUL becomes U+FFFD (the replacement character) instead of
    failing the whole write; SQLite keeps the string as it came.
    """

    impl = String
    cache_ok = True

    def process_bind_param(self, value: str | None, dialect: Dialect) -> str | None:
        if value is not None and dialect.name == "postgresql":
            return value.replace("\x00", "\ufffd")
        return value


class MissionRow(Base):
    __tablename__ = "missions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(ClientText(128))
    status: Mapped[str] = mapped_column(String(32), index=True)
    method: Mapped[str] = mapped_column(String(64))
    submitted: Mapped[dict[str, Any]] = mapped_column(JSON)
    plan: Mapped[dict[str, Any]] = mapped_column(JSON)
    progress: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    results: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(UtcDateTime, default=_now)
    updated_at: Mapped[dt.datetime] = mapped_column(UtcDateTime, default=_now, onupdate=_now)


class SchemaRow(Base):
    __tablename__ = "schema_version"

    version: Mapped[int] = mapped_column(Integer, primary_key=True)


class EventRow(Base):
    __tablename__ = "events"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id"), index=True)
    time_s: Mapped[float] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(32))
    vehicle_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    task_id: Mapped[str | None] = mapped_column(ClientText(80), nullable=True)
    detail: Mapped[str] = mapped_column(ClientText(500), default="")


class Store:
    """The database layer the API and the executor share."""

    def __init__(self, url: str) -> None:
        self.engine = open_engine(url)
        try:
            Base.metadata.create_all(self.engine)
        except DBAPIError as exc:
            self.engine.dispose()
            raise _unavailable(url, exc) from exc
        self.sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._check_schema(url)

    def _check_schema(self, url: str) -> None:
        with self.sessions.begin() as s:
            versions = list(s.scalars(select(SchemaRow.version)))
            if not versions:
                s.add(SchemaRow(version=SCHEMA_VERSION))
            elif versions != [SCHEMA_VERSION]:
                raise SchemaError(
                    f"database {masked(url)} has schema version {versions} but this server "
                    f"uses {SCHEMA_VERSION}: use another database_url or data_dir"
                )

    def mark_interrupted(self) -> int:
        """Missions left flying by a previous run become ``interrupted``; returns how many."""
        with self.sessions.begin() as s:
            rows = s.scalars(
                select(MissionRow).where(MissionRow.status.in_(("planned", "running", "paused")))
            )
            count = 0
            for row in rows:
                row.status = "interrupted"
                count += 1
            return count

    def interrupted(self) -> list[int]:
        """Ids of the missions that are ``interrupted`` (to resume or abort), oldest first."""
        with self.sessions() as s:
            query = select(MissionRow.id).where(MissionRow.status == "interrupted")
            return list(s.scalars(query.order_by(MissionRow.id)))

    def add_mission(
        self,
        name: str,
        method: str,
        submitted: dict[str, Any],
        plan: dict[str, Any],
        progress: dict[str, Any],
    ) -> int:
        """Store a new mission and its plan in one transaction; returns its id."""
        with self.sessions.begin() as s:
            row = MissionRow(
                name=name,
                status="planned",
                method=method,
                submitted=submitted,
                plan=plan,
                progress=progress,
            )
            s.add(row)
            s.flush()
            return row.id

    def update(self, mission_id: int, **fields: Any) -> None:
        """Update status / progress / results of a mission."""
        with self.sessions.begin() as s:
            row = s.get(MissionRow, mission_id)
            if row is None:
                raise KeyError(mission_id)
            for key, value in fields.items():
                setattr(row, key, value)

    def add_event(
        self,
        mission_id: int,
        time_s: float,
        kind: str,
        vehicle_id: int | None = None,
        task_id: str | None = None,
        detail: str = "",
    ) -> None:
        with self.sessions.begin() as s:
            s.add(
                EventRow(
                    mission_id=mission_id,
                    time_s=time_s,
                    kind=kind,
                    vehicle_id=vehicle_id,
                    task_id=task_id,
                    detail=detail[:500],
                )
            )

    def mission(self, mission_id: int) -> MissionRow | None:
        with self.sessions() as s:
            return s.get(MissionRow, mission_id)

    def missions(self, limit: int = 100) -> list[MissionRow]:
        with self.sessions() as s:
            return list(s.scalars(select(MissionRow).order_by(MissionRow.id.desc()).limit(limit)))

    def events(self, mission_id: int, after_id: int = 0) -> list[EventRow]:
        with self.sessions() as s:
            query = select(EventRow).where(
                EventRow.mission_id == mission_id, EventRow.id > after_id
            )
            return list(s.scalars(query.order_by(EventRow.id)))

    def close(self) -> None:
        self.engine.dispose()


def check_database(url: str) -> None:
    """Connect once (bounded) so that a URL that cannot work fails before serving starts."""
    engine = open_engine(url)
    try:
        with engine.connect():
            pass
    except DBAPIError as exc:
        raise _unavailable(url, exc) from exc
    finally:
        engine.dispose()


def open_engine(url: str) -> Engine:
    """An engine for ``url``, set up for its dialect; a URL that cannot work fails here."""
    try:
        parsed = make_url(url)
        if parsed.get_backend_name() == "sqlite":
            if parsed.database and parsed.database != ":memory:":
                Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
            engine = create_engine(parsed, json_serializer=_to_json)
            event.listen(engine, "connect", _sqlite_wal)
            return engine
        connect_args: dict[str, Any] = {}
        if parsed.get_backend_name() == "postgresql":
            connect_args["connect_timeout"] = CONNECT_TIMEOUT_S
        # Pre-ping: a pooled connection that a database restart broke is replaced, not used.
        return create_engine(
            parsed, json_serializer=_to_json, connect_args=connect_args, pool_pre_ping=True
        )
    except ImportError as exc:
        hint = " (PostgreSQL's driver: pip install 'swarmlink[postgres]')"
        raise _unavailable(url, exc, hint) from exc
    except (ArgumentError, NoSuchModuleError, ValueError) as exc:
        raise _unavailable(url, exc) from exc


def masked(url: str) -> str:
    """``url`` with its password replaced by ``***`` (for errors and logs)."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except (ArgumentError, ValueError):
        return re.sub(r"(://[^:/@]*:)[^@]*@", r"\1***@", url)


def _unavailable(url: str, exc: BaseException, hint: str = "") -> DatabaseUnavailable:
    cause = getattr(exc, "orig", None) or exc
    reason = (str(cause).strip().splitlines() or [""])[0]
    return DatabaseUnavailable(
        f"database_url {masked(url)} cannot be used: {type(cause).__name__}: {reason}{hint}"
    )


def _to_json(value: Any) -> str:
    return json.dumps(value, default=str)


def _sqlite_wal(connection: Any, _record: Any) -> None:
    """WAL journal: readers do not wait for the writer; NORMAL sync is safe with it."""
    cursor = connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=NORMAL")
    cursor.close()
