"""The process part of ``swarmlink bench sitl``: one fleet as K real processes.

The fleet runs as ``python -m sitl --processes K --speedup 0``; the bench's
ground station flies every vehicle over MAVLink and reads each process's
clock from its telemetry. With two processes on a two-core machine the bench
shares a core with one of them, so it must take little of the CPU it measures:
while the window runs it reads its socket only every ``_LOOK_EVERY_S`` (the
kernel drops what overflows the socket's buffer meanwhile, which costs the
senders nothing more), throws away what waited, and decodes only the
LOCAL_POSITION_NED (picked by the message id in the MAVLink 2 header) that
arrives in the next ``_FRESH_S``. Draining every datagram of 50 vehicles at
about 5x real time took about a tenth of a core, and slowed the process that
shared its core. The fleet's real-time factor is its slowest process's: in wall time
as the machine's load allowed, and per CPU second of each process (what it
reaches on a core of its own, which a shared machine cannot always give).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.bench import POINT_EVERY_S, BenchConfig, GroundStation, free_base_port
from sitl.fleet import FleetConfig
from sitl.multiprocess import split

_LPN = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
_STARTUP_S = 120.0
"""Wall-time bound on start-up and take-off [s]."""
_LOOK_EVERY_S = 0.2
"""Wall time between two looks at the fleet's clocks during the window [s]."""
_FRESH_S = 0.03
"""How long a look listens after throwing away what waited [s]."""


@dataclass
class ProcessResult:
    """One run of the fleet as `processes` processes."""

    vehicles: int
    processes: int
    rtf: float
    """Slowest process: sim seconds per wall second over the window."""
    rtf_per_process: list[float]
    cpu_rtf: float
    """Slowest process: sim seconds per CPU second, i.e. its RTF on a core of its own."""
    cpu_rtf_per_process: list[float]
    flying: int


def _is_lpn(data: bytes) -> bool:
    return (
        len(data) > 10
        and data[0] == mavlink2.PROTOCOL_MARKER_V2
        and int.from_bytes(data[7:10], "little") == _LPN
    )


class _Watch:
    """Latest (sim time [s], altitude [m], wall time seen [s]) per system id."""

    def __init__(self, gcs: GroundStation) -> None:
        self.gcs = gcs
        self.seen: dict[int, tuple[float, float, float]] = {}

    def update(self) -> None:
        """Decode every waiting LOCAL_POSITION_NED."""
        now = time.monotonic()
        for data in self.gcs.drain(_is_lpn):
            for msg in self.gcs.mav.parse_buffer(data) or []:
                if msg.get_type() == "LOCAL_POSITION_NED":
                    self.seen[msg.get_srcSystem()] = (msg.time_boot_ms / 1000.0, -msg.z, now)

    def look(self) -> None:
        """Drop what waited (old, or cut short by a full buffer); read what comes next."""
        self.gcs.drain()
        time.sleep(_FRESH_S)
        self.update()

    def sim_s(self, sysid: int) -> float:
        return self.seen[sysid][0] if sysid in self.seen else 0.0


def _sim_processes(proc: subprocess.Popen[bytes], processes: int) -> list[int]:
    """PIDs of the processes that run vehicles, in system-id order (spawn order)."""
    if processes == 1:
        return [proc.pid]
    path = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    return [int(c) for c in path.read_text().split()]


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _check_alive(proc: subprocess.Popen[bytes], log: IO[str]) -> None:
    if proc.poll() is not None:
        log.seek(0)
        raise RuntimeError(f"sitl exited with {proc.returncode}:\n{log.read()[-2000:]}")


def _take_off(
    proc: subprocess.Popen[bytes], watch: _Watch, n: int, spacing: float, log: IO[str]
) -> int:
    """Command every vehicle until all fly above 2 m (bounded); how many fly."""
    gcs, deadline = watch.gcs, time.monotonic() + _STARTUP_S
    next_cmd, pointed = 0.0, False
    while time.monotonic() < deadline:
        _check_alive(proc, log)
        watch.update()
        up = [s for s in range(1, n + 1) if s in watch.seen and watch.seen[s][1] > 2.0]
        if len(up) == n and pointed:
            return n
        if time.monotonic() >= next_cmd:
            next_cmd = time.monotonic() + 0.25
            for sysid in range(1, n + 1):
                if sysid in up:
                    gcs.fly_to_random_point(sysid, spacing)
                else:
                    gcs.take_off(sysid)
            pointed = len(up) == n
        time.sleep(0.01)
    raise RuntimeError(f"only {len(up)} of {n} vehicles took off in {_STARTUP_S:.0f} s")


def run_processes(n: int, processes: int, cfg: BenchConfig) -> ProcessResult:
    """Fly `n` vehicles split over `processes` processes; time each process's clock."""
    base = free_base_port(n)
    gcs = GroundStation(base, cfg.seed)
    spacing = FleetConfig().spacing_m
    argv = [sys.executable, "-m", "sitl", "-n", str(n), "--processes", str(processes),
            "--speedup", "0", "--base-port", str(base), "--out", f"127.0.0.1:{gcs.port}",
            "--no-gcs", "--model", cfg.model, "--log-level", "WARNING"]  # fmt: skip
    if cfg.control_hz is not None:
        argv += ["--control-hz", str(cfg.control_hz)]
    log = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log)
    watch = _Watch(gcs)
    firsts = [first for first, _ in split(n, 1, processes)]
    try:
        flying = _take_off(proc, watch, n, spacing, log)
        pids = _sim_processes(proc, processes)
        if len(pids) != processes:
            raise RuntimeError(f"expected {processes} simulator processes, found {pids}")
        watch.look()
        start = {p: watch.seen[p] for p in firsts}
        cpu0 = [_cpu_s(pid) for pid in pids]
        next_point = watch.sim_s(firsts[0]) + POINT_EVERY_S
        while min(watch.sim_s(p) - start[p][0] for p in firsts) < cfg.process_window_s:
            _check_alive(proc, log)
            time.sleep(_LOOK_EVERY_S)
            watch.look()
            if watch.sim_s(firsts[0]) >= next_point:
                next_point += POINT_EVERY_S
                for sysid in range(1, n + 1):
                    gcs.heartbeat(sysid)
                    gcs.fly_to_random_point(sysid, spacing)
        cpu = [_cpu_s(pid) - c0 for pid, c0 in zip(pids, cpu0, strict=True)]
        sim = [watch.seen[p][0] - start[p][0] for p in firsts]
        rtfs = [d / (watch.seen[p][2] - start[p][2]) for d, p in zip(sim, firsts, strict=True)]
        cpu_rtfs = [d / c for d, c in zip(sim, cpu, strict=True)]
        return ProcessResult(n, processes, min(rtfs), rtfs, min(cpu_rtfs), cpu_rtfs, flying)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        gcs.close()
        log.close()
