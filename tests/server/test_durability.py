"""What keeps a long-running server bounded and its database sound."""

from __future__ import annotations

import asyncio
import os
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from sqlalchemy import text

from server.mavlink import link as link_module
from server.mavlink.link import MavlinkLink
from server.mavlink.tlog import TlogWriter
from server.settings import Settings
from server.storage import SCHEMA_VERSION, SchemaError, SchemaRow, Store
from server.writer import StoreWriter
from tests.server.conftest import free_udp_port, open_client
from tests.server.test_plans_api import _with_positions


def check_foreign_schema_is_refused(url: str) -> None:
    """A database recorded with another schema version is refused, naming both versions.

    Shared with the PostgreSQL tests (``test_storage_postgres.py``), which pass their URL.
    """
    store = Store(url)
    with store.sessions.begin() as s:
        row = s.get(SchemaRow, SCHEMA_VERSION)
        assert row is not None
        row.version = SCHEMA_VERSION + 1
    store.close()
    with pytest.raises(
        SchemaError,
        match=rf"schema version \[{SCHEMA_VERSION + 1}\] but this server uses {SCHEMA_VERSION}",
    ):
        Store(url)


def test_sqlite_runs_in_wal_mode_and_a_foreign_schema_is_refused(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    store = Store(url)
    with store.engine.connect() as c:
        assert c.execute(text("PRAGMA journal_mode")).scalar() == "wal"
    store.close()
    check_foreign_schema_is_refused(url)


def test_the_writer_keeps_order_and_flush_waits_for_it() -> None:
    writer = StoreWriter()
    seen: list[int] = []

    async def main() -> None:
        for k in range(200):
            writer.submit(seen.append, k)
        writer.submit(lambda: 1 / 0)  # a failing write is logged, and the rest go on
        writer.submit(seen.append, 200)
        await writer.flush()

    asyncio.run(main())
    writer.close()
    assert seen == list(range(201)) and writer.failed == 1


def test_a_flush_cancelled_while_it_waits_leaves_the_writer_working() -> None:
    """A flush given up (a start-up task cancelled at shutdown) must not kill the thread:
    it did, and every later flush (the shutdown's) waited forever."""
    writer = StoreWriter()
    gate = threading.Event()
    seen: list[int] = []

    async def main() -> None:
        writer.submit(gate.wait, 5.0)  # the thread is busy while the flush waits
        waiting = asyncio.ensure_future(writer.flush())
        await asyncio.sleep(0.05)
        waiting.cancel()
        await asyncio.sleep(0.05)  # the cancellation reaches the flush's future
        gate.set()
        writer.submit(seen.append, 1)
        await asyncio.wait_for(writer.flush(), 5.0)

    asyncio.run(main())
    writer.close()
    assert seen == [1] and writer.failed == 0


def test_parsers_are_kept_for_a_bounded_number_of_peers(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(link_module, "MAX_PEERS", 8)
    link = MavlinkLink(250, 191)
    peer = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    beat = peer.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, 3, 0, 0, 0).pack(peer)
    for port in range(40):
        link.receive(None, beat, ("127.0.0.1", 20000 + port))  # type: ignore[arg-type]
    assert len(link._parsers) == 8
    assert link.stats["peers_forgotten"] == 32 and link.stats["accepted"] == 40


def test_tlogs_rotate_by_size_and_old_ones_are_deleted(tmp_path: Path) -> None:
    directory = tmp_path / "tlogs"
    directory.mkdir()
    old = directory / "20000101-000000.tlog"
    old.write_bytes(b"x")
    week_ago = time.time() - 7 * 86400
    os.utime(old, (week_ago, week_ago))
    writer = TlogWriter(directory, max_bytes=200, keep_s=86400.0)
    assert not old.exists()
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, 3, 0, 0, 0)
    msg.pack(mav)
    for _ in range(30):
        writer(msg, ("127.0.0.1", 1))
    writer.close()
    files = sorted(directory.glob("*.tlog"))
    assert len(files) >= 3 and all(f.stat().st_size <= 200 + 40 for f in files)


def test_oversized_bodies_and_missions_are_refused_and_nothing_is_stored(tmp_path: Path) -> None:
    settings = Settings(
        mavlink=[f"udpin:127.0.0.1:{free_udp_port()}"],
        data_dir=tmp_path,
        max_body_bytes=4096,
        max_vehicles=3,
    )
    mission = _with_positions("heterogeneous_5x5.json")
    with open_client(settings) as client:
        padded = {**mission, "name": "x" * 100}
        big = client.post("/api/v1/missions", content=b" " * 5000 + str(padded).encode())
        assert big.status_code == 413, big.text
        many = client.post("/api/v1/plans", json=mission)
        assert many.status_code == 422, many.text
        assert many.json()["detail"][0]["loc"] == ["body", "vehicles"]
        assert client.get("/api/v1/missions").json() == []
