"""MAVLink 2 signing: with a key, only signed commands count and all telemetry is signed."""

from __future__ import annotations

import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import signing
from sitl.bench import free_base_port
from sitl.cli import build_parser
from tests.sitl.mavlink_peer import MavlinkPeer

M = mavlink2
PASSPHRASE = "swarmlink test key"


def test_keys() -> None:
    hex_key = "ab" * 32
    assert signing.key_from_text(hex_key) == bytes.fromhex(hex_key)
    assert len(signing.key_from_text(PASSPHRASE)) == 32
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--signing-key", ""])


@pytest.mark.slow
def test_signed_vehicle() -> None:
    key = signing.key_from_text(PASSPHRASE)
    good, unsigned, wrong = MavlinkPeer(), MavlinkPeer(sysid=254), MavlinkPeer(sysid=253)
    signing.enable(good.mav, key)
    signing.enable(wrong.mav, signing.key_from_text("not the key"))
    base = free_base_port(1)
    cmd = [sys.executable, "-m", "sitl", "-n", "1", "--speedup", "4", "--base-port", str(base),
           "--out", f"127.0.0.1:{good.port}", "--data-dir", "", "--signing-key", PASSPHRASE,
           "--log-level", "WARNING"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    addr = ("127.0.0.1", base + 1)
    try:
        hb = good.wait_for("HEARTBEAT", 1, lambda m: m.system_status == M.MAV_STATE_STANDBY,
                           timeout_s=20.0)  # fmt: skip
        assert hb._signed and good.mav.signing.goodsig_count > 0  # telemetry is signed
        custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        for peer in (unsigned, wrong):
            with pytest.raises(TimeoutError):
                peer.command(addr, 1, M.MAV_CMD_DO_SET_MODE, custom, M.COPTER_MODE_LOITER,
                             timeout_s=1.0)  # fmt: skip
        # The good peer read nothing while the others waited: its socket may be full of
        # old telemetry, and a full socket drops what comes next (the ACK below).
        good.drain()
        hb = good.wait_for("HEARTBEAT", 1)
        assert hb.custom_mode == M.COPTER_MODE_STABILIZE  # neither command took effect
        assert good.command(addr, 1, M.MAV_CMD_DO_SET_MODE, custom, M.COPTER_MODE_LOITER,
                            attempts=3) == 0  # fmt: skip
        good.wait_for("HEARTBEAT", 1, lambda m: m.custom_mode == M.COPTER_MODE_LOITER)
        ss = good.wait_for("SYS_STATUS", 1, lambda m: m.errors_comm >= 2, timeout_s=5.0)
        assert ss.errors_comm >= 2  # the two rejected commands, counted as malformed
    finally:
        proc.terminate()
        proc.wait(10.0)
        for peer in (good, unsigned, wrong):
            peer.close()
