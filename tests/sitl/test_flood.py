"""A 10 000 per second command flood, with malformed and foreign packets, at one vehicle of three.

The flooded vehicle keeps answering and flying; the fleet's clock (seen in the
other vehicles' time_boot_ms) keeps at least half the pace it had before the
flood, measured in the same run, so the verdict holds on a busy machine.
"""

from __future__ import annotations

import math
import multiprocessing
import socket
import subprocess
import sys
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.bench import free_base_port
from tests.sitl.mavlink_peer import MavlinkPeer

pytestmark = pytest.mark.slow

M = mavlink2
SPEEDUP = 4.0
FLOOD_HZ = 10_000
FLOOD_MAX_S = 120.0  # the flood lasts until the test stops it, at most this long
COMMAND_ATTEMPTS = 4  # a flooded socket may drop a ground station's command: it retries


def flood(port: int, stop: Any, started: Any, count: Any, seconds: float, rate_hz: int,
          seed: int) -> None:
    """Send `rate_hz` datagrams a second to `port` until `stop` is set.

    Commands, garbage and commands for a foreign target, interleaved. `started` is set
    once sending has begun (a spawned process can take seconds to get there on a busy
    machine) and `count` holds the datagrams sent so far.
    """
    import random

    rng = random.Random(seed)
    mav = M.MAVLink(None, srcSystem=77, srcComponent=1)
    command = mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)
    foreign = mav.command_long_encode(99, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0,
                                      0).pack(mav)  # fmt: skip
    garbage = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80))) for _ in range(20)]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    start = time.monotonic()
    sent = 0
    while not stop.is_set() and (now := time.monotonic()) - start < seconds:
        due = int((now - start) * rate_hz)
        while sent < due:
            k = sent % 10
            data = garbage[sent % 20] if k == 0 else foreign if k == 1 else command
            try:
                sock.sendto(data, ("127.0.0.1", port))
            except OSError:
                pass
            sent += 1
        count.value = sent
        started.set()
        time.sleep(0.001)
    sock.close()


def boot_ms(peer: MavlinkPeer, sysid: int) -> tuple[float, int]:
    m = peer.wait_for("SYSTEM_TIME", sysid, timeout_s=10.0)
    return time.monotonic(), m.time_boot_ms


def test_flood_at_one_vehicle(tmp_path: object) -> None:
    peer = MavlinkPeer()
    base = free_base_port(3)
    cmd = [sys.executable, "-m", "sitl", "-n", "3", "--speedup", str(SPEEDUP), "--base-port",
           str(base), "--out", f"127.0.0.1:{peer.port}", "--data-dir", "", "--log-level",
           "WARNING"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    addr = ("127.0.0.1", base + 1)
    ctx = multiprocessing.get_context("spawn")
    stop, started, sent = ctx.Event(), ctx.Event(), ctx.Value("q", 0)
    flooder = ctx.Process(
        target=flood, args=(base + 1, stop, started, sent, FLOOD_MAX_S, FLOOD_HZ, 5), daemon=True
    )
    try:
        peer.wait_for("HEARTBEAT", 1, lambda m: m.system_status == M.MAV_STATE_STANDBY,
                      timeout_s=20.0)  # fmt: skip
        w0, t0 = boot_ms(peer, 2)
        while (w1 := boot_ms(peer, 2))[0] - w0 < 1.5:
            pass
        calm_pace = (w1[1] - t0) / 1000.0 / (w1[0] - w0)
        flooder.start()
        assert started.wait(60.0), "the flooder never started sending"
        time.sleep(0.5)
        w0, t0 = boot_ms(peer, 2)
        sent_before = sent.value
        # The flooded vehicle answers every command and flies.
        custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        tries = {"timeout_s": 3.0, "attempts": COMMAND_ATTEMPTS}
        assert peer.command(addr, 1, M.MAV_CMD_DO_SET_MODE, custom, M.COPTER_MODE_GUIDED,
                            **tries) == 0  # fmt: skip
        assert peer.command(addr, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, **tries) == 0
        assert peer.command(addr, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0, **tries) == 0
        peer.wait_for("GLOBAL_POSITION_INT", 1, lambda m: m.relative_alt > 4700, timeout_s=20.0)
        for _ in range(5):
            assert peer.command(addr, 1, M.MAV_CMD_REQUEST_MESSAGE,
                                M.MAVLINK_MSG_ID_HOME_POSITION, **tries) == 0  # fmt: skip
        assert flooder.is_alive()  # all of that happened under the flood
        w1, t1 = boot_ms(peer, 3)
        flood_hz = (sent.value - sent_before) / (w1 - w0)
        assert flood_hz > 1000, f"the flood reached only {flood_hz:.0f} datagrams/s"
        pace = (t1 - t0) / 1000.0 / (w1 - w0)
        assert pace > 0.5 * calm_pace, (
            f"fleet ran at {pace:.2f}x under the flood, {calm_pace:.2f}x before it "
            f"({SPEEDUP}x asked)"
        )
        stop.set()
        flooder.join(10.0)
        # The garbage was read and counted as malformed. Whether the budget dropped any of
        # the flood depends on how fast this machine sent and read it (a starved vehicle
        # reads less than its budget, and the kernel drops the rest): test_peer_budget.py
        # checks the budget itself.
        ss = peer.wait_for("SYS_STATUS", 1, lambda m: m.errors_comm > 0, timeout_s=10.0)
        assert 0 <= ss.drop_rate_comm <= 10_000
        lp = peer.wait_for("LOCAL_POSITION_NED", 1)
        assert math.dist((lp.x, lp.y, lp.z), (0.0, 0.0, -5.0)) < 0.5  # still holding its point
    finally:
        if flooder.is_alive():
            flooder.terminate()
        proc.terminate()
        proc.wait(10.0)
        peer.close()
