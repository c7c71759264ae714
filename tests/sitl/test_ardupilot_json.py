"""ArduPilot's JSON physics interface, played by a constructed SITL over loopback UDP."""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from collections.abc import Iterator

import pytest

from sitl.ardupilot_json import (
    SERVO_MAGIC_16,
    SERVO_MAGIC_32,
    ArduPilotJsonServer,
    parse_servo_packet,
)
from sitl.physics import World
from sitl.vehicle_models import QUAD_1500

HOVER_US = 1000 + round(1000 * QUAD_1500.hover_rpm / QUAD_1500.max_rpm)


def servo_packet(count: int, pwm: list[int], rate: int = 400, magic: int = SERVO_MAGIC_16) -> bytes:
    channels = 16 if magic == SERVO_MAGIC_16 else 32
    pwm = pwm + [1000] * (channels - len(pwm))
    return struct.pack(f"<HHI{channels}H", magic, rate, count, *pwm)


class FakeSitl:
    """Plays one ArduPilot SITL instance: sends servo frames, reads the JSON lines back."""

    def __init__(self, server: ArduPilotJsonServer, instance: int = 0) -> None:
        self.server = server
        self.addr = ("127.0.0.1", server.port(instance))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.0)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def replies(self, expect: int = 1, timeout_s: float = 2.0) -> list[dict]:
        """Let the server read what was sent; every line it answered (bounded wait)."""
        out: list[dict] = []
        deadline = time.monotonic() + (timeout_s if expect else 0.1)
        while time.monotonic() < deadline and (not expect or len(out) < expect):
            self.server.poll(0.005)
            while True:
                try:
                    data = self.sock.recv(65535)
                except BlockingIOError:
                    break
                text = data.decode()
                assert text.startswith("\n") and text.endswith("\n") and " " not in text
                out.append(json.loads(text))
        return out

    def frame(self, count: int, pwm: list[int], rate: int = 400) -> dict:
        self.send(servo_packet(count, pwm, rate))
        got = self.replies()
        assert len(got) == 1, got
        return got[0]

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def world() -> Iterator[World]:
    w = World(400.0)
    yield w
    w.close()


def make_server(world: World, n: int) -> ArduPilotJsonServer:
    for base in range(29002, 60000, 997):
        try:
            return ArduPilotJsonServer(world, QUAD_1500, [(5.0 * i, 0.0, 0.0) for i in range(n)],
                                       base_port=base)  # fmt: skip
        except OSError:
            continue
    raise RuntimeError("no free ports")


def test_servo_packet_layouts() -> None:
    pkt = parse_servo_packet(servo_packet(7, [1100, 1200, 1300, 1400], rate=1200))
    assert pkt is not None and (pkt.frame_rate_hz, pkt.frame_count) == (1200, 7)
    assert pkt.pwm_us[:5] == (1100, 1200, 1300, 1400, 1000) and len(pkt.pwm_us) == 16
    wide = parse_servo_packet(servo_packet(1, [1500] * 4, magic=SERVO_MAGIC_32))
    assert wide is not None and len(wide.pwm_us) == 32
    assert parse_servo_packet(servo_packet(1, [1500] * 4, magic=1234)) is None
    assert parse_servo_packet(servo_packet(1, [1500] * 4)[:-2]) is None


def test_frames_step_once_and_answer_with_every_field(world: World) -> None:
    server = make_server(world, 1)
    sitl = FakeSitl(server)
    try:
        sitl.send(servo_packet(1, [1500] * 4, magic=4321))
        sitl.send(b"\x1a\x48 not a servo packet")
        assert sitl.replies(expect=0) == [] and server.time_s == 0.0
        assert server.instances[0].stats.rejected == 2
        first = sitl.frame(1, [1000] * 4)
        assert set(first) >= {"timestamp", "imu", "position", "velocity", "attitude", "quaternion"}
        assert set(first["imu"]) == {"gyro", "accel_body"}
        assert first["timestamp"] == pytest.approx(1.0 / 400.0)
        for count in range(2, 6):  # the first step settles the ground contact
            line = sitl.frame(count, [1000] * 4)
        assert line["timestamp"] == pytest.approx(5.0 / 400.0)
        # standing on the ground: the accelerometer feels 1 g upwards, i.e. -z in FRD
        assert line["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -9.81], abs=0.1)
        assert line["position"] == pytest.approx([0.0, 0.0, 0.0], abs=0.01)
        assert line["quaternion"] == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-3)
        # ArduPilot re-sends a frame it got no answer for: answered again, not stepped
        again = sitl.frame(5, [1000] * 4)
        assert again == line and server.instances[0].stats.repeats == 1
        sixth = sitl.frame(6, [1000] * 4)
        assert sixth["timestamp"] == pytest.approx(6.0 / 400.0)
        # a frame rate change is followed: the next step is 1/1200 s
        seventh = sitl.frame(7, [1000] * 4, rate=1200)
        assert seventh["timestamp"] - sixth["timestamp"] == pytest.approx(1.0 / 1200.0)
        assert server.instances[0].stats.frames == 7
    finally:
        sitl.close()
        server.close()


def test_full_throttle_climbs_and_a_restart_resets_the_vehicle(world: World) -> None:
    server = make_server(world, 1)
    sitl = FakeSitl(server)
    try:
        line: dict = {}
        for count in range(1, 201):  # 0.5 s at 400 Hz, all four motors at full power
            line = sitl.frame(count, [2000] * 4)
        assert line["position"][2] < -0.3 and line["velocity"][2] < -1.0  # NED: up is -z
        assert line["imu"]["accel_body"][2] < -12.0  # thrust well above weight
        sitl.send(servo_packet(205, [2000] * 4))
        assert len(sitl.replies()) == 1
        assert server.instances[0].stats.lost == 4
        restarted = sitl.frame(1, [1000] * 4)
        assert server.instances[0].stats.resets == 1
        assert restarted["position"] == pytest.approx([0.0, 0.0, 0.0], abs=0.01)
    finally:
        sitl.close()
        server.close()


def test_motor_order_is_arducopter_quad_x(world: World) -> None:
    """Motors 3 (front-left) and 2 (back-left) faster: left side up, a roll to the right."""
    server = make_server(world, 1)
    sitl = FakeSitl(server)
    try:
        world.reset_vehicle(0, (0.0, 0.0, 10.0))
        line: dict = {}
        for count in range(1, 41):
            line = sitl.frame(count, [HOVER_US, HOVER_US + 60, HOVER_US + 60, HOVER_US])
        assert line["imu"]["gyro"][0] > 0.2 and line["attitude"][0] > 0.01
        assert abs(line["imu"]["gyro"][1]) < 0.2 * line["imu"]["gyro"][0]
    finally:
        sitl.close()
        server.close()


def test_instances_step_in_lockstep(world: World) -> None:
    server = make_server(world, 2)
    a, b = FakeSitl(server, 0), FakeSitl(server, 1)
    try:
        assert server.port(1) == server.port(0) + 10
        a.send(servo_packet(1, [1000] * 4))
        b.send(servo_packet(1, [1000] * 4))
        got_a, got_b = a.replies(), b.replies()
        assert len(got_a) == len(got_b) == 1 and got_a[0]["timestamp"] == got_b[0]["timestamp"]
        a.send(servo_packet(2, [1000] * 4))
        assert a.replies(expect=0) == []  # waits for b
        assert server.time_s == pytest.approx(1.0 / 400.0)
        b.send(servo_packet(2, [1000] * 4))
        assert len(b.replies()) == 1 and len(a.replies()) == 1
        # each instance reports from its own spawn point
        assert got_b[0]["position"] == pytest.approx([0.0, 0.0, 0.0], abs=0.01)
    finally:
        a.close()
        b.close()
        server.close()


def test_a_silent_instance_leaves_the_lockstep(world: World) -> None:
    clock = [0.0]
    server = make_server(world, 2)
    server._wall = lambda: clock[0]
    a, b = FakeSitl(server, 0), FakeSitl(server, 1)
    try:
        a.send(servo_packet(1, [1000] * 4))
        b.send(servo_packet(1, [1000] * 4))
        assert len(a.replies()) == 1 and len(b.replies()) == 1
        a.send(servo_packet(2, [1000] * 4))
        assert a.replies(expect=0) == []
        clock[0] += server.stale_s + 0.5  # b went silent; a re-sends as ArduPilot does
        a.send(servo_packet(2, [1000] * 4))
        assert len(a.replies()) == 1
    finally:
        a.close()
        b.close()
        server.close()


def test_sitl_command_line_serves_the_json_backend() -> None:
    """`python -m sitl --backend ardupilot-json` answers frames until its physics duration."""
    from sitl.cli import main

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    result: list[int] = []
    argv = ["--backend", "ardupilot-json", "-n", "1", "--json-port", str(port), "--duration",
            "0.05", "--log-level", "WARNING"]  # fmt: skip
    thread = threading.Thread(target=lambda: result.append(main(argv)), daemon=True)
    thread.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.2)
    answered, count = 0, 0
    try:
        deadline = time.monotonic() + 30.0
        while thread.is_alive() and time.monotonic() < deadline:
            count += 1
            sock.sendto(servo_packet(count, [1000] * 4), ("127.0.0.1", port))
            try:
                line = json.loads(sock.recv(65535))
                answered += 1
            except TimeoutError:
                count -= 1  # not up yet: send the same frame again
        thread.join(timeout=5.0)
    finally:
        sock.close()
    assert result == [0]
    assert answered == 20 and line["timestamp"] == pytest.approx(0.05)
