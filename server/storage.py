"""Persistence of missions, plans, events and results (SQLite by default, any SQLAlchemy URL).

Each submission is stored in one transaction together with its plan, so a
rejected or failed submission leaves nothing half-stored. Missions that were
flying when the server stopped are marked ``interrupted`` at the next start:
nothing a client submitted is lost. SQLite runs in WAL mode (readers never wait
for the writer thread), and the schema's version is recorded in the database
and checked at start: a database from another version is refused, not misread.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    String,
    create_engine,
    event,
    select,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, sessionmaker

SCHEMA_VERSION = 1
"""Version of the tables below; bump it (and migrate) on any change to them."""


class SchemaError(RuntimeError):
    """The database was written by a server with another schema version."""


class Base(DeclarativeBase):
    pass


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class MissionRow(Base):
    __tablename__ = "missions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(128))
    status: Mapped[str] = mapped_column(String(32), index=True)
    method: Mapped[str] = mapped_column(String(64))
    submitted: Mapped[dict[str, Any]] = mapped_column(JSON)
    plan: Mapped[dict[str, Any]] = mapped_column(JSON)
    progress: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    results: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True), default=_now)
    updated_at: Mapped[dt.datetime] = mapped_column(
        DateTime(timezone=True), default=_now, onupdate=_now
    )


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
    task_id: Mapped[str | None] = mapped_column(String(80), nullable=True)
    detail: Mapped[str] = mapped_column(String(500), default="")


class Store:
    """The database layer the API and the executor share."""

    def __init__(self, url: str) -> None:
        if url.startswith("sqlite:///"):
            Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
        self.engine = create_engine(url, json_serializer=lambda o: json.dumps(o, default=str))
        if url.startswith("sqlite"):
            event.listen(self.engine, "connect", _sqlite_wal)
        Base.metadata.create_all(self.engine)
        self.sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._check_schema()

    def _check_schema(self) -> None:
        with self.sessions.begin() as s:
            versions = list(s.scalars(select(SchemaRow.version)))
            if not versions:
                s.add(SchemaRow(version=SCHEMA_VERSION))
            elif versions != [SCHEMA_VERSION]:
                raise SchemaError(
                    f"database schema version {versions} but this server uses "
                    f"{SCHEMA_VERSION}: use another database_url or data_dir"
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


def _sqlite_wal(connection: Any, _record: Any) -> None:
    """WAL journal: readers do not wait for the writer; NORMAL sync is safe with it."""
    cursor = connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=NORMAL")
    cursor.close()
