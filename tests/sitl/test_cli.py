"""The command line: options, errors and clean shutdown of a real process."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from sitl.bench import free_base_port
from sitl.cli import build_parser, config_from_args, main
from sitl.fleet import spawn_point


def test_defaults() -> None:
    cfg = config_from_args(build_parser().parse_args([]))
    assert (cfg.vehicles, cfg.model, cfg.speedup, cfg.sysid_start) == (6, "quad", 1.0, 1)
    assert (cfg.bind_host, cfg.base_port, cfg.spacing_m) == ("127.0.0.1", 14580, 5.0)
    assert cfg.outputs == [("127.0.0.1", 14540), ("127.0.0.1", 14550)]
    assert (cfg.home.lat_deg, cfg.home.lon_deg, cfg.home.alt_m) == (47.397742, 8.545594, 488.0)
    cfg = config_from_args(build_parser().parse_args(["--no-gcs", "--speedup", "inf"]))
    assert cfg.outputs == [("127.0.0.1", 14540)] and cfg.speedup == float("inf")


def test_spawn_points_follow_the_sysid() -> None:
    assert spawn_point(1, 5.0) == (0.0, 0.0, 0.0)
    assert spawn_point(10, 5.0) == (45.0, 0.0, 0.0)
    assert spawn_point(12, 5.0) == (5.0, 5.0, 0.0)


@pytest.mark.parametrize(
    "argv",
    [["--sysid-start", "245", "-n", "1"], ["--sysid-start", "249", "-n", "3"],
     ["--sysid-start", "240", "-n", "8"], ["--control-hz", "100"], ["-n", "0"]],
)  # fmt: skip
def test_bad_configurations_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*argv, "--duration", "0.01", "--base-port", "47000"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sitl: error:") and err.count("\n") == 1


def test_port_in_use_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        code = main(["-n", "1", "--base-port", str(port - 1), "--duration", "0.01", "--out",
                     "127.0.0.1:9"])  # fmt: skip
    assert code == 2
    assert f"127.0.0.1:{port}" in capsys.readouterr().err


def test_runs_for_a_duration() -> None:
    argv = ["-n", "2", "--speedup", "0", "--duration", "2", "--base-port", str(free_base_port(2)),
            "--out", "127.0.0.1:9", "--log-level", "WARNING"]  # fmt: skip
    assert main(argv) == 0


def _start_sitl() -> subprocess.Popen[str]:
    """`python -m sitl` on free ports, once it has logged that its vehicles are up."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for _ in range(3):
        argv = [sys.executable, "-m", "sitl", "-n", "2", "--base-port", str(free_base_port(2)),
                "--out", "127.0.0.1:9"]  # fmt: skip
        proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=env)
        assert proc.stderr is not None
        deadline = time.monotonic() + 20.0
        seen = []
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            seen.append(line)
            if "vehicles up" in line:
                return proc
            if not line and proc.poll() is not None:
                break
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        if proc.returncode != 2:  # 2: a port was taken meanwhile; try other ports
            break
    raise AssertionError("sitl did not start:\n" + "".join(seen))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP],
                         ids=lambda s: s.name)  # fmt: skip
def test_a_stop_signal_ends_the_process_with_128_plus_the_signal(sig: signal.Signals) -> None:
    proc = _start_sitl()
    try:
        proc.send_signal(sig)
        assert proc.wait(timeout=10.0) == 128 + sig
        assert proc.stderr is not None
        assert "stopped at sim time" in proc.stderr.read()  # a clean stop, not a traceback
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
