"""Nothing a client submitted is lost when the server restarts."""

from pathlib import Path

from server.storage import Store


def check_missions_survive_restart(url: str) -> None:
    """Missions, plans, events and results outlive their Store; flying ones become interrupted.

    Shared with the PostgreSQL tests (``test_storage_postgres.py``), which pass their URL.
    """
    store = Store(url)
    done = store.add_mission("a", "hungarian", {"name": "a"}, {"routes": []}, {})
    store.update(done, status="completed", results={"tasks_done": 3})
    flying = store.add_mission("b", "sequential", {"name": "b"}, {"routes": []}, {})
    store.update(flying, status="running")
    store.add_event(flying, 1.5, "takeoff", 1, None, "to 10 m")
    paused = store.add_mission("c", "hungarian", {"name": "c"}, {"routes": []}, {})
    store.update(paused, status="paused")
    store.close()

    again = Store(url)
    assert again.mark_interrupted() == 2
    assert again.mission(paused).status == "interrupted"
    assert again.mission(done).status == "completed"
    assert again.mission(done).results == {"tasks_done": 3}
    assert again.mission(flying).status == "interrupted"
    assert [e.kind for e in again.events(flying)] == ["takeoff"]
    assert again.mission(flying).submitted == {"name": "b"}
    again.close()


def test_missions_survive_restart_and_flying_ones_are_marked_interrupted(tmp_path: Path) -> None:
    check_missions_survive_restart(f"sqlite:///{tmp_path / 'db.sqlite'}")
