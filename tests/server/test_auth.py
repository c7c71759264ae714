"""Access control: a bearer token on mutating endpoints, generated once, owner-only."""

from __future__ import annotations

import stat
from pathlib import Path

from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from tests.server.conftest import free_udp_port
from tests.server.test_missions_api import _connected, _mission


def _settings(tmp_path: Path, **extra: object) -> Settings:
    return Settings(
        mavlink=[f"udpin:127.0.0.1:{free_udp_port()}"], data_dir=tmp_path, require_token=True,
        **extra,
    )  # fmt: skip


def test_mutations_need_the_token_written_owner_only_and_kept(tmp_path: Path, capfd) -> None:
    with TestClient(create_app(_settings(tmp_path))) as client:
        path = tmp_path / "api_token"
        token = path.read_text().strip()
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        assert token in capfd.readouterr().err  # printed once, at generation
        for headers in ({}, {"Authorization": "Bearer wrong-token-wrong-token"}):
            refused = client.post("/api/v1/missions", json=_mission(), headers=headers)
            assert refused.status_code == 401 and refused.headers["WWW-Authenticate"] == "Bearer"
            assert client.post("/api/v1/missions/1/abort", headers=headers).status_code == 401
        allowed = client.post(
            "/api/v1/missions", json=_mission(), headers={"Authorization": f"Bearer {token}"}
        )
        assert allowed.status_code == 409  # past the door: no vehicle is connected
        assert client.get("/api/v1/missions").status_code == 200  # reads are open by default
    with TestClient(create_app(_settings(tmp_path))) as client:
        assert token not in capfd.readouterr().err  # the stored token is reused, not printed
        assert client.app.state.token == token  # type: ignore[attr-defined]


def test_reads_can_be_closed_too(tmp_path: Path) -> None:
    with TestClient(create_app(_settings(tmp_path, open_reads=False))) as client:
        assert client.get("/api/v1/missions").status_code == 401
        assert client.get("/api/v1/health").status_code == 200
        token = (tmp_path / "api_token").read_text().strip()
        ok = client.get("/api/v1/vehicles", headers={"Authorization": f"Bearer {token}"})
        assert ok.status_code == 200


def test_the_token_is_required_by_default() -> None:
    assert Settings().require_token and Settings().open_reads


def test_unauthenticated_mutations_get_401_and_store_nothing(settings: Settings, fleet) -> None:
    """Every mutating operation of the OpenAPI schema without the token: 401, nothing stored,
    with a fleet connected so that the same submission with the token is stored."""
    with TestClient(create_app(settings)) as client:
        fleet(2)
        _connected(client, 2)
        schema = client.get("/openapi.json").json()
        tried = []
        for path, operations in schema["paths"].items():
            for method in sorted(operations.keys() & {"post", "put", "patch", "delete"}):
                url = path.replace("{mission_id}", "1").replace("{task_id}", "t1")
                for headers in ({}, {"Authorization": "Bearer not-the-token-not-the-token"}):
                    reply = client.request(method, url, json=_mission(), headers=headers)
                    assert reply.status_code == 401, (method, path, reply.text)
                tried.append(f"{method} {path}")
        assert len(tried) >= 7, tried  # missions, plans, tasks add/cancel, pause/resume/abort
        assert client.get("/api/v1/missions").json() == []
        token = client.app.state.token  # type: ignore[attr-defined]
        reply = client.post(
            "/api/v1/missions", json=_mission(), headers={"Authorization": f"Bearer {token}"}
        )
        assert reply.status_code == 201, reply.text
        assert [m["id"] for m in client.get("/api/v1/missions").json()] == [reply.json()["id"]]
