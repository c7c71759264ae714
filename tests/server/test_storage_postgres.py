"""The store and the API on a real PostgreSQL server (a throwaway cluster on loopback).

The SQLite behaviours (``test_storage.py``, ``test_durability.py``) are run again
on a PostgreSQL URL; the writer-thread and time-zone checks run on both backends.
A URL that cannot work fails at start, naming it with its password masked.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import socket
import subprocess
import sys
import threading
import time
from functools import partial
from pathlib import Path

import pytest
from sqlalchemy import text

from server import storage
from server.settings import Settings
from server.storage import DatabaseUnavailable, Store, check_database
from server.writer import StoreWriter
from tests.server.conftest import free_udp_port, open_client, wait_until
from tests.server.postgres import PostgresCluster, postgres, postgres_url  # noqa: F401
from tests.server.test_durability import check_foreign_schema_is_refused
from tests.server.test_missions_api import _connected, _mission
from tests.server.test_storage import check_missions_survive_restart


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """The same test on a SQLite file and on a fresh PostgreSQL database."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'db.sqlite'}"
    cluster: PostgresCluster = request.getfixturevalue("postgres")
    return cluster.new_database()


def _closed_port() -> int:
    """A loopback TCP port nobody listens on (connections to it are refused)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_missions_survive_restart_on_postgresql(postgres_url: str) -> None:  # noqa: F811
    check_missions_survive_restart(postgres_url)
    store = Store(postgres_url)
    with store.engine.connect() as c:  # real JSON columns, not text, on PostgreSQL
        assert c.execute(text("SELECT pg_typeof(submitted)::text FROM missions")).first() == (
            "json",
        )
        names = c.execute(text("SELECT submitted->>'name' FROM missions ORDER BY id"))
        assert [n for (n,) in names] == ["a", "b", "c"]
    store.close()


def test_a_foreign_schema_is_refused_on_postgresql(postgres_url: str) -> None:  # noqa: F811
    check_foreign_schema_is_refused(postgres_url)
    with pytest.raises(storage.SchemaError, match="database postgresql\\+psycopg://postgres@"):
        Store(postgres_url)


def test_a_nul_in_a_client_string_does_not_fail_the_write(database_url: str) -> None:
    """PostgreSQL's text cannot hold NUL: there it becomes U+FFFD; SQLite keeps it."""
    store = Store(database_url)
    mission_id = store.add_mission("a\x00b", "hungarian", {"name": "a\x00b"}, {}, {})
    store.add_event(mission_id, 0.0, "done", 1, "t\x00", "held")
    row, (event,) = store.mission(mission_id), store.events(mission_id)
    kept = "\x00" if database_url.startswith("sqlite") else "\ufffd"
    assert row.name == f"a{kept}b" and event.task_id == f"t{kept}"
    assert row.submitted == {"name": "a\x00b"}  # JSON escapes it: kept on both
    store.close()


def test_times_are_read_back_in_utc(database_url: str) -> None:
    store = Store(database_url)
    before = dt.datetime.now(dt.UTC)
    mission_id = store.add_mission("t", "hungarian", {}, {}, {})
    row = store.mission(mission_id)
    assert row is not None and row.created_at.tzinfo == dt.UTC
    assert abs((row.created_at - before).total_seconds()) < 5
    store.close()


def test_writer_threads_write_while_the_loop_reads(database_url: str) -> None:
    """Two writer threads (two missions) write at once while a reader pages through events."""
    store = Store(database_url)
    missions = [store.add_mission(name, "hungarian", {}, {}, {}) for name in ("a", "b")]
    writers = [StoreWriter(), StoreWriter()]
    count = 200
    seen: dict[int, list[tuple[int, float]]] = {m: [] for m in missions}
    stop = threading.Event()

    def read_until_done() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and any(len(v) < count for v in seen.values()):
            if stop.is_set():
                return
            for m in missions:
                after = seen[m][-1][0] if seen[m] else 0
                seen[m] += [(e.id, e.time_s) for e in store.events(m, after_id=after)]
            time.sleep(0.01)

    async def write() -> None:
        for k in range(count):
            for writer, m in zip(writers, missions, strict=True):
                writer.submit(store.add_event, m, float(k), "reached", 1, f"t{k}", "")
                if k % 50 == 0:
                    writer.submit(partial(store.update, m, progress={"tasks_done": k}))
        await asyncio.gather(*(w.flush() for w in writers))

    reader = threading.Thread(target=read_until_done)
    reader.start()
    try:
        asyncio.run(write())
    except BaseException:
        stop.set()
        raise
    finally:
        for writer in writers:
            writer.close()
        reader.join(70)
    assert [w.failed for w in writers] == [0, 0]
    for m in missions:
        ids = [i for i, _ in seen[m]]
        assert ids == sorted(set(ids)), "an event read twice or out of order"
        assert [t for _, t in seen[m]] == [float(k) for k in range(count)]
        assert store.mission(m).progress == {"tasks_done": 150}
    store.close()


@pytest.fixture
def settings(tmp_path: Path, postgres_url: str) -> Settings:  # noqa: F811
    """The server's settings of ``conftest.py``, on a PostgreSQL database."""
    return Settings(
        mavlink=[f"udpin:127.0.0.1:{free_udp_port()}"],
        data_dir=tmp_path,
        database_url=postgres_url,
        vehicle_timeout_s=5.0,
        command_timeout_s=0.5,
    )


def test_a_mission_flown_over_http_is_kept_for_the_next_server(settings: Settings, fleet) -> None:
    fleet(2)
    with open_client(settings) as client:
        _connected(client, 2)
        reply = client.post("/api/v1/missions", json=_mission())
        assert reply.status_code == 201, reply.text
        mission_id = reply.json()["id"]
        wait_until(
            lambda: client.get(f"/api/v1/missions/{mission_id}").json()["status"] == "completed",
            60,
            "the mission to complete",
        )
    with open_client(settings) as again:  # a new app, the same database
        view = again.get(f"/api/v1/missions/{mission_id}").json()
        assert view["status"] == "completed" and view["name"] == "t"
        assert sum(r["tasks_done"] for r in view["results"]["vehicles"]) == 3
        assert view["plan"] and view["created_at"].endswith("+00:00")
        events = again.get(f"/api/v1/missions/{mission_id}/events").text
        assert events.count('"kind": "done"') == 3
        assert [m["id"] for m in again.get("/api/v1/missions").json()] == [mission_id]


def test_an_unknown_dialect_is_refused_naming_the_url() -> None:
    with pytest.raises(DatabaseUnavailable, match=r"nosuch://u:\*\*\*@db/x cannot be used"):
        check_database("nosuch://u:secret@db/x")


def test_an_unreachable_server_is_refused_at_start_with_the_password_masked() -> None:
    url = f"postgresql+psycopg://u:secret@127.0.0.1:{_closed_port()}/x"
    with pytest.raises(DatabaseUnavailable) as caught:
        Store(url)
    assert "u:***@127.0.0.1" in str(caught.value) and "secret" not in str(caught.value)
    assert "OperationalError" in str(caught.value)


def test_a_silent_server_is_given_up_after_the_connect_timeout(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(storage, "CONNECT_TIMEOUT_S", 2)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as silent:  # accepts, never answers
        silent.bind(("127.0.0.1", 0))
        silent.listen(4)
        url = f"postgresql+psycopg://u@127.0.0.1:{silent.getsockname()[1]}/x"
        started = time.monotonic()
        with pytest.raises(DatabaseUnavailable, match="cannot be used"):
            check_database(url)
        assert 1.5 < time.monotonic() - started < 10


def test_the_app_does_not_start_on_a_bad_url(tmp_path: Path) -> None:
    settings = Settings(
        mavlink=[f"udpin:127.0.0.1:{free_udp_port()}"],
        data_dir=tmp_path,
        database_url=f"postgresql+psycopg://u:secret@127.0.0.1:{_closed_port()}/x",
    )
    with pytest.raises(DatabaseUnavailable, match=r"u:\*\*\*@127\.0\.0\.1"):
        with open_client(settings):
            pass


@pytest.mark.slow
def test_serve_exits_2_with_one_line_naming_the_url(tmp_path: Path) -> None:
    url = f"postgresql+psycopg://u:secret@127.0.0.1:{_closed_port()}/x"
    done = subprocess.run(
        [str(Path(sys.executable).parent / "swarmlink"), "serve", "--database-url", url,
         "--mavlink", f"udpin:127.0.0.1:{free_udp_port()}", "--data-dir", str(tmp_path),
         "--port", str(_closed_port())],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert "swarmlink serve: error: database_url postgresql+psycopg://u:***@" in done.stderr
    assert "secret" not in done.stderr and "Traceback" not in done.stderr
