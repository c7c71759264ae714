"""MAVLink 2 signing on the server's side: the SITL's key format, signed sends, unsigned ignored."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from server.mavlink import signing
from server.settings import Settings
from sitl.signing import key_from_text as sitl_key
from tests.server.conftest import open_client, wait_until
from tests.server.fake_vehicle import FakeVehicle
from tests.server.test_missions_api import _mission

PASSPHRASE = "swarmlink test passphrase"


def test_keys_are_read_as_the_sitl_reads_them(tmp_path: Path) -> None:
    for text in (PASSPHRASE, "ab" * 32, "AB" * 32, "ab" * 31):
        assert signing.key_from_text(text) == sitl_key(text)
    with pytest.raises(ValueError, match="empty"):
        signing.key_from_text(" \n")
    path = tmp_path / "key"
    path.write_text("0f" * 32 + "\n")
    assert Settings(signing_key_file=path).signing_bytes() == bytes.fromhex("0f" * 32)
    with pytest.raises(ValidationError, match="not both"):
        Settings(signing_key=PASSPHRASE, signing_key_file=path)
    with pytest.raises(ValidationError, match="cannot read"):
        Settings(signing_key_file=tmp_path / "missing")
    assert Settings().signing_bytes() is None


def test_a_signing_server_hears_only_correctly_signed_vehicles(settings: Settings) -> None:
    key = signing.key_from_text(PASSPHRASE)
    port = int(settings.mavlink[0].rsplit(":", 1)[1])
    vehicles = [FakeVehicle(k, ("127.0.0.1", port), (5.0 * k, 0.0, 0.0)) for k in (1, 2, 3)]
    good, _unsigned, wrong = vehicles
    signing.enable(good.mav, key)
    signing.verify_only(good.parser, key)  # it parses only what is signed with the key
    signing.enable(wrong.mav, signing.key_from_text("another key"))
    with open_client(settings.model_copy(update={"signing_key": PASSPHRASE})) as client:
        for v in vehicles:
            v.start()
        try:
            wait_until(lambda: client.app.state.link.stats["rejected"] >= 20, 10,  # type: ignore[attr-defined]
                       "the unsigned and wrongly signed vehicles' traffic")  # fmt: skip
            wait_until(lambda: "HEARTBEAT" in good.received, 10, "the server's signed heartbeat")
            assert [v["id"] for v in client.get("/api/v1/vehicles").json()] == [1]
            reply = client.post("/api/v1/missions", json=_mission(3))
            assert reply.status_code == 409 and "[2, 3] are not connected" in reply.text
            health = client.get("/api/v1/health").json()
            assert health["mavlink"]["rejected"] >= 20 and health["mavlink"]["accepted"] >= 1
        finally:
            for v in vehicles:
                v.stop()
