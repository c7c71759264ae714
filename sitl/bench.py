"""``swarmlink bench sitl``: how fast the fleet flies against its own bare physics.

For each fleet size, every vehicle is armed, takes off and flies between
guided points, all of it commanded over real MAVLink UDP by a bench ground
station, with the default telemetry streaming to it. The main loop runs
unpaced in blocks; between blocks the same world is snapshotted, stepped
bare (`World.step` with the motors held: rotor loads, PyBullet's step, state
read-back; no autopilot, no MAVLink) and restored, so both figures come from
the same bodies at the same moment. Reported per size, as medians over the
blocks: the real-time factor, physics steps per second flying and bare, their
ratio, and the loop's cost per physics step split into state machine,
autopilot, physics, and MAVLink (telemetry out, datagrams in), all in the
main loop's CPU time (the wall-time RTF beside it), so that other work on a
shared machine does not inflate them.

A second part runs the largest fleet as real ``python -m sitl`` processes,
``--processes 1`` against ``--processes 2``, commanded and timed over MAVLink
alone (each process's clock read from its telemetry), and reports both
real-time factors and their ratio (see `sitl.bench_processes`).
"""

from __future__ import annotations

import json
import logging
import os
import random
import socket
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.fleet import Fleet, FleetConfig, FleetError, spawn_point

logger = logging.getLogger(__name__)

GCS_SYSID, GCS_COMPID = 255, 190
TAKEOFF_ALT_M = 5.0
POINT_EVERY_S = 4.0
"""Sim seconds between new guided points for every vehicle."""
_POSITION_ONLY = (
    mavlink2.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)  # fmt: skip
"""type_mask: position only (velocity, acceleration, yaw and yaw rate ignored)."""


@dataclass
class BenchConfig:
    """What to run; the defaults are the full benchmark."""

    sizes: list[int] = field(default_factory=lambda: [1, 6, 20, 50])
    process_vehicles: int = 50
    """Fleet size of the --processes 1 vs 2 comparison (0: skip it)."""
    blocks: int = 7
    block_s: float = 2.0
    """Sim seconds per measured block."""
    warmup_s: float = 12.0
    """Sim seconds before measuring (take-off and the first guided point)."""
    process_window_s: float = 20.0
    """Sim seconds timed in the process comparison."""
    process_repeats: int = 3
    """Alternating --processes 1 / 2 runs; the median run of each is reported."""
    model: str = "quad"
    control_hz: float | None = None
    """Autopilot rate [Hz]; None: the fleet's default."""
    seed: int = 8

    @classmethod
    def short(cls) -> BenchConfig:
        """A few seconds in all, for tests."""
        return cls(sizes=[1, 3], process_vehicles=4, blocks=2, block_s=0.5, warmup_s=6.0,
                   process_window_s=2.0, process_repeats=1)  # fmt: skip


class GroundStation:
    """The bench's MAVLink peer: commands every vehicle over UDP, reads telemetry sparingly."""

    def __init__(self, base_port: int, seed: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port: int = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        self.base_port = base_port
        self.rng = random.Random(seed)

    def _send(self, sysid: int, msg: mavlink2.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", self.base_port + sysid))
        self.mav.seq = (self.mav.seq + 1) % 256

    def take_off(self, sysid: int) -> None:
        """Heartbeat, GUIDED, arm and take off (idempotent: repeat until flying)."""
        m = self.mav
        self._send(sysid, m.heartbeat_encode(mavlink2.MAV_TYPE_GCS,
                                             mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0))  # fmt: skip
        self._send(sysid, m.set_mode_encode(sysid, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                            mavlink2.COPTER_MODE_GUIDED))  # fmt: skip
        self._send(
            sysid,
            m.command_long_encode(
                sysid, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            ),
        )
        self._send(
            sysid,
            m.command_long_encode(
                sysid, 1, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, TAKEOFF_ALT_M
            ),
        )

    def heartbeat(self, sysid: int) -> None:
        """The ground station's heartbeat (keeps a GCS failsafe quiet)."""
        self._send(
            sysid,
            self.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0
            ),
        )

    def fly_to_random_point(self, sysid: int, spacing_m: float) -> None:
        """A guided point within 2 m of the vehicle's spawn point, 4..6 m up."""
        x, y, _ = spawn_point(sysid, spacing_m)
        r = self.rng
        east, north = x + r.uniform(-2.0, 2.0), y + r.uniform(-2.0, 2.0)
        up = r.uniform(TAKEOFF_ALT_M - 1.0, TAKEOFF_ALT_M + 1.0)
        self._send(sysid, self.mav.set_position_target_local_ned_encode(
            0, sysid, 1, mavlink2.MAV_FRAME_LOCAL_NED, _POSITION_ONLY, north, east, -up,
            0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip

    def drain(self, keep: Callable[[bytes], bool] = lambda _d: False) -> list[bytes]:
        """Read every waiting datagram; return those `keep` accepts."""
        out: list[bytes] = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return out
            if keep(data):
                out.append(data)

    def close(self) -> None:
        self.sock.close()


@dataclass
class SizeResult:
    """Medians over the blocks of one fleet size."""

    vehicles: int
    flying: int
    rtf: float
    """Sim seconds per CPU second of the main loop (step + inbound): the real-time factor
    on a core of its own."""
    wall_rtf: float
    """Sim seconds per wall second of the main loop, as the machine's load allowed."""
    steps_per_s: float
    """Physics steps per CPU second, flying with telemetry."""
    bare_steps_per_s: float
    """Physics steps per CPU second of `World.step` alone, same world, as many steps."""
    ratio: float
    """steps_per_s / bare_steps_per_s."""
    us_per_step: dict[str, float]
    """Main-loop CPU time per physics step by phase [us]."""
    physics_per_control: int
    """Physics steps per control step."""


EPHEMERAL_FIRST_PORT = 32768
"""Linux's first ephemeral port: blocks stay below it, so a socket bound to port 0 later
(the ground station's, a client's) cannot land inside a fleet's block."""


def free_base_port(n: int) -> int:
    """A base port with base+1 .. base+n free right now, below the ephemeral range."""
    rng = random.Random(os.getpid())
    for _ in range(100):
        base = rng.randrange(20000, EPHEMERAL_FIRST_PORT - n - 1)
        socks = []
        try:
            for k in range(1, n + 1):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise FleetError("no free block of UDP ports")


class _Flight:
    """One in-process fleet flown by a `GroundStation` on the sim clock."""

    def __init__(self, n: int, cfg: BenchConfig) -> None:
        base = free_base_port(n)
        self.gcs = GroundStation(base, cfg.seed)
        fleet_cfg = FleetConfig(vehicles=n, model=cfg.model, speedup=0.0, base_port=base,
                                outputs=[("127.0.0.1", self.gcs.port)])  # fmt: skip
        if cfg.control_hz is not None:
            fleet_cfg.control_hz = cfg.control_hz
        self.fleet = Fleet(fleet_cfg)
        self.fleet.phase_clock = time.thread_time
        self.spacing = fleet_cfg.spacing_m
        self._next_cmd = 0.0
        self._next_point = cfg.warmup_s / 2.0

    def advance(self, sim_s: float) -> tuple[float, float]:
        """Fly `sim_s` [s]; (CPU, wall) time of the main loop alone (the GCS not counted)."""
        fleet, cpu, wall = self.fleet, time.thread_time, time.perf_counter
        end = fleet.clock.time_s + sim_s - 0.5 * fleet.clock.dt
        busy = elapsed = 0.0
        while fleet.clock.time_s < end:
            self._command(fleet.clock.time_s)
            w0, t0 = wall(), cpu()
            fleet.step()
            t1 = cpu()
            fleet.poll(0.0)
            t2 = cpu()
            elapsed += wall() - w0
            fleet.times.inbound_s += t2 - t1
            busy += t2 - t0
        self.gcs.drain()
        return busy, elapsed

    def _command(self, now: float) -> None:
        if now >= self._next_cmd:
            self._next_cmd = now + 1.0
            for v in self.fleet.vehicles:
                if v.copter.flying:
                    self.gcs.heartbeat(v.sysid)
                else:
                    self.gcs.take_off(v.sysid)
        if now >= self._next_point:
            self._next_point = now + POINT_EVERY_S
            for v in self.fleet.vehicles:
                self.gcs.fly_to_random_point(v.sysid, self.spacing)

    def flying(self) -> int:
        return sum(1 for v in self.fleet.vehicles if v.copter.flying and v.state.z > 2.0)

    def bare(self, steps: int) -> float:
        """CPU time of `steps` bare physics steps of this world, then put it back [s]."""
        world = self.fleet.world
        snap = world.snapshot()
        t0 = time.thread_time()
        for _ in range(steps):
            world.step()
        cpu = time.thread_time() - t0
        world.restore(snap)
        return cpu

    def close(self) -> None:
        self.fleet.close()
        self.gcs.close()


_PHASES = ("state_machine", "autopilot", "physics", "telemetry", "inbound")


def run_size(n: int, cfg: BenchConfig) -> SizeResult:
    """Fly `n` vehicles and measure them against their bare physics (see module doc)."""
    flight = _Flight(n, cfg)
    try:
        flight.advance(cfg.warmup_s)
        rtf: list[float] = []
        wall_rtf: list[float] = []
        rate: list[float] = []
        bare: list[float] = []
        costs: dict[str, list[float]] = {k: [] for k in _PHASES}
        ratio = flight.fleet.ratio
        for _ in range(cfg.blocks):
            t = flight.fleet.times
            before = {k: getattr(t, f"{k}_s") for k in _PHASES}
            steps0 = t.physics_steps
            busy, elapsed = flight.advance(cfg.block_s)
            steps = t.physics_steps - steps0
            rtf.append(cfg.block_s / busy)
            wall_rtf.append(cfg.block_s / elapsed)
            rate.append(steps / busy)
            for k in _PHASES:
                costs[k].append((getattr(t, f"{k}_s") - before[k]) / steps * 1e6)
            bare.append(steps / flight.bare(steps))
        med = statistics.median
        return SizeResult(
            vehicles=n, flying=flight.flying(), rtf=med(rtf), wall_rtf=med(wall_rtf),
            steps_per_s=med(rate),
            bare_steps_per_s=med(bare), ratio=med(r / b for r, b in zip(rate, bare, strict=True)),
            us_per_step={k: med(v) for k, v in costs.items()}, physics_per_control=ratio,
        )  # fmt: skip
    finally:
        flight.close()


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def run_benchmark(
    cfg: BenchConfig, out_dir: Path, command: str, cpu: int | None = None,
    report: Callable[[str], None] = print,
) -> dict:  # fmt: skip
    """Run both parts, print the tables, write ``sitl_bench.json`` and ``.md``; the results."""
    from sitl.bench_processes import ProcessResult, run_processes

    everything = os.sched_getaffinity(0)
    meta: dict[str, object] = {
        "command": command, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpus": os.cpu_count(), "load_before": _load(), "pinned_cpu": cpu,
    }  # fmt: skip
    sizes = []
    try:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        for n in cfg.sizes:
            res = run_size(n, cfg)
            sizes.append(res)
            report(_size_row(res))
    finally:
        os.sched_setaffinity(0, everything)
    procs = []
    if cfg.process_vehicles:
        runs: dict[int, list[ProcessResult]] = {1: [], 2: []}
        for _ in range(cfg.process_repeats):  # alternated, so a change of load hits both
            for k in (1, 2):
                runs[k].append(run_processes(cfg.process_vehicles, k, cfg))
                p = runs[k][-1]
                report(f"{cfg.process_vehicles} vehicles, --processes {k}: RTF {p.rtf:.2f} "
                       f"(wall), {p.cpu_rtf:.2f} (own core)")  # fmt: skip
        procs = [sorted(runs[k], key=lambda r: r.rtf)[len(runs[k]) // 2] for k in (1, 2)]
    meta["load_after"] = _load()
    result: dict[str, object] = {
        "meta": meta, "config": asdict(cfg), "sizes": [asdict(r) for r in sizes],
        "processes": [asdict(p) for p in procs],
    }  # fmt: skip
    if len(procs) == 2:
        result["processes_ratio"] = procs[1].rtf / procs[0].rtf
        result["processes_cpu_ratio"] = procs[1].cpu_rtf / procs[0].cpu_rtf
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "sitl_bench.json").write_text(json.dumps(result, indent=2) + "\n")
    md = markdown(result)
    (out_dir / "sitl_bench.md").write_text(md)
    report(md)
    return result


_HEADER = ("| vehicles | flying | RTF (CPU) | RTF (wall) | steps/s flying | steps/s bare |"
           " flying/bare | state machine"
           " | autopilot | physics | telemetry | inbound |\n"
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")  # fmt: skip


def _size_row(r: SizeResult) -> str:
    c = r.us_per_step
    return (f"| {r.vehicles} | {r.flying} | {r.rtf:.2f} | {r.wall_rtf:.2f} | {r.steps_per_s:.0f} | "
            f"{r.bare_steps_per_s:.0f} | {100 * r.ratio:.0f}% | {c['state_machine']:.0f} | "
            f"{c['autopilot']:.0f} | {c['physics']:.0f} | {c['telemetry']:.0f} | "
            f"{c['inbound']:.0f} |")  # fmt: skip


def markdown(result: dict) -> str:
    """The report as markdown tables."""
    m = result["meta"]
    lines = [
        "# SITL fleet speed", "",
        f"`{m['command']}` on {m['date']}, {m['cpus']} CPUs, load average before "
        f"{m['load_before']}, after {m['load_after']}"
        + (f", in-process part pinned to CPU {m['pinned_cpu']}" if m["pinned_cpu"] is not None
           else "") + ".", "",
        f"Physics {FleetConfig().physics_hz:g} Hz, autopilot and state machine every "
        f"{result['sizes'][0]['physics_per_control'] if result['sizes'] else '?'} physics "
        "steps. Every vehicle armed, airborne and flying between guided points, default "
        "telemetry on; "
        "medians over blocks. Bare: `World.step` of the same world with the motors held "
        "(snapshot, step, restore). Throughput, costs and RTF (CPU) are in CPU time of the "
        "main loop, which other work on the machine does not inflate; RTF (wall) is what the "
        "load allowed. Costs are per physics step [us].", "",
        _HEADER,
    ]  # fmt: skip
    lines += [_size_row(SizeResult(**r)) for r in result["sizes"]]
    if result["processes"]:
        repeats = result["config"]["process_repeats"]
        lines += ["", f"The fleet as real processes, median of {repeats} alternating runs each:",
                  "", "| vehicles | processes | RTF (wall) | per process | RTF (own core) | "
                  "per process |", "|---:|---:|---:|---|---:|---|"]  # fmt: skip
        for p in result["processes"]:
            per = ", ".join(f"{x:.2f}" for x in p["rtf_per_process"])
            cpu = ", ".join(f"{x:.2f}" for x in p["cpu_rtf_per_process"])
            lines.append(f"| {p['vehicles']} | {p['processes']} | {p['rtf']:.2f} | {per} | "
                         f"{p['cpu_rtf']:.2f} | {cpu} |")  # fmt: skip
        if "processes_ratio" in result:
            lines += [
                "",
                f"--processes 2 / --processes 1: {result['processes_ratio']:.2f}x in "
                f"wall time, {result['processes_cpu_ratio']:.2f}x with a core each.",
            ]
    return "\n".join(lines) + "\n"
