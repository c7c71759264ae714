"""``swarmlink bench server``: the control tick at 6, 20 and 50 vehicles, idle and under load.

For each fleet size a SITL fleet and the server run as separate processes (as
``swarmlink up`` starts them) and fly a mission that holds every vehicle over a
waypoint. The tick (latest telemetry of every vehicle, observations, one
batched controller call, every setpoint encoded and sent) is timed by the
executor itself; its p50, p99 and max over each phase come from the mission's
``tick_ms``. Phase one: nothing else runs. Phase two: ``readers`` concurrent
HTTP clients read the fleet and the mission while ``submitters`` clients plan
missions (``POST /plans``, lns) in a loop; their request latencies are
recorded too. A table is printed and JSON written under ``--out``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

PLAN_QUERY: dict[str, str | float] = {"method": "lns", "time_limit_s": 1.0}
"""What each plan submitter asks for: a search allocator with a one-second budget."""
TICK_BUDGET_MS = 100.0
"""A tick's period at the default 10 Hz control rate [ms]."""


def add_bench_subcommands(kinds: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = kinds.add_parser(
        "server",
        help="control tick p50/p99/max at 6/20/50 vehicles, idle and under HTTP load",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--sizes", nargs="+", type=int, default=[6, 20, 50])
    p.add_argument("--seconds", type=float, default=20.0, help="length of each phase [s, wall]")
    p.add_argument("--readers", type=int, default=200)
    p.add_argument("--submitters", type=int, default=5)
    p.add_argument("--speedup", type=float, default=1.0, help="SITL speed-up")
    p.add_argument("--out", type=Path, default=Path("benchmarks/server"))
    p.set_defaults(func=run_bench)


def run_bench(args: argparse.Namespace) -> int:
    rows = [_one_size(n, args) for n in args.sizes]
    report = {"load_before": os.getloadavg(), "speedup": args.speedup, "seconds": args.seconds,
              "readers": args.readers, "submitters": args.submitters, "rows": rows}  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tick.json").write_text(json.dumps(report, indent=2))
    print(_table(rows))
    print(f"load average before: {report['load_before']}; JSON in {args.out / 'tick.json'}")
    return 0


def _port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _one_size(n: int, args: argparse.Namespace) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix=f"bench-server-{n}-"))
    http, mav = _port(socket.SOCK_STREAM), _port()
    window = str(max(50, int(args.seconds * 10)))
    env = {**os.environ, "SWARMLINK_TICK_WINDOW": window}
    py = sys.executable
    server = subprocess.Popen(
        [py, "-m", "server", "serve", "--port", str(http), "--mavlink",
         f"udpin:127.0.0.1:{mav}", "--data-dir", str(tmp), "--log-level", "WARNING"],
        env=env, stdout=(tmp / "server.log").open("w"), stderr=subprocess.STDOUT,
    )  # fmt: skip
    sitl = subprocess.Popen(
        [py, "-m", "sitl", "-n", str(n), "--speedup", str(args.speedup), "--base-port",
         str(_port() + 100), "--out", f"127.0.0.1:{mav}", "--log-level", "WARNING"],
        stdout=(tmp / "sitl.log").open("w"), stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        return asyncio.run(_measure(n, f"http://127.0.0.1:{http}/api/v1", args, tmp))
    finally:
        for proc in (server, sitl):
            proc.terminate()
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()


async def _measure(n: int, base: str, args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    async with httpx.AsyncClient(base_url=base, timeout=60) as client:
        await _until(client, lambda c: _connected(c, n), 180)
        token = (tmp / "api_token").read_text().strip()  # written by the server at its start
        client.headers["Authorization"] = f"Bearer {token}"
        mission = {"name": f"bench-{n}", "hold_s": 600.0, "takeoff_alt_m": 10.0,
                   "vehicles": [{"id": k} for k in range(1, n + 1)],
                   "waypoints": [[5.0 * ((k - 1) % 10), 20.0 + 5.0 * ((k - 1) // 10), 10.0]
                                 for k in range(1, n + 1)]}  # fmt: skip
        reply = await client.post("/missions", json=mission)
        if reply.status_code != 201:
            raise RuntimeError(f"mission refused ({reply.status_code}): {reply.text}")
        mission_id = reply.json()["id"]
        await _until(client, lambda c: _all_flying(c, mission_id), 300)
        await asyncio.sleep(args.seconds)
        idle = await _ticks(client, mission_id)
        latencies = await _load(base, mission_id, args, client.headers)
        busy = await _ticks(client, mission_id)
        await client.post(f"/missions/{mission_id}/abort")
    return {"vehicles": n, "idle": idle, "loaded": busy, "http": latencies,
            "load_after": os.getloadavg()}  # fmt: skip


async def _until(client: httpx.AsyncClient, check: Any, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if await check(client):
                return
        except httpx.HTTPError:
            pass
        await asyncio.sleep(0.5)
    raise RuntimeError(f"timed out after {timeout_s:.0f} s")


async def _connected(client: httpx.AsyncClient, n: int) -> bool:
    fleet = (await client.get("/vehicles")).json()
    return sum(1 for v in fleet if v["connected"] and v["position"] is not None) >= n


async def _all_flying(client: httpx.AsyncClient, mission_id: int) -> bool:
    view = (await client.get(f"/missions/{mission_id}")).json()
    return {v["phase"] for v in view["progress"]["vehicles"].values()} == {"flying"}


async def _ticks(client: httpx.AsyncClient, mission_id: int) -> dict[str, Any]:
    view = (await client.get(f"/missions/{mission_id}")).json()
    return dict(view["progress"]["tick_ms"])


async def _load(
    base: str, mission_id: int, args: argparse.Namespace, headers: httpx.Headers
) -> dict[str, Any]:
    """Readers and plan submitters for ``args.seconds``; request latencies [ms]."""
    stop = time.monotonic() + args.seconds
    reads: list[float] = []
    plans: list[float] = []
    codes: dict[int | str, int] = {}
    plan_body = {"vehicles": [{"id": k, "position": [5.0 * k, 0.0, 0.0]} for k in range(1, 7)],
                 "waypoints": [[3.0 * k, 30.0, 10.0] for k in range(20)]}  # fmt: skip
    limits = httpx.Limits(max_connections=args.readers + args.submitters)

    async def reader(client: httpx.AsyncClient, k: int) -> None:
        path = "/vehicles" if k % 2 else f"/missions/{mission_id}"
        while time.monotonic() < stop:
            t = time.perf_counter()
            try:
                code: int | str = (await client.get(path)).status_code
            except httpx.HTTPError as exc:  # counted, not fatal: the server under load
                code = type(exc).__name__
            reads.append(1000 * (time.perf_counter() - t))
            codes[code] = codes.get(code, 0) + 1

    async def submitter(client: httpx.AsyncClient) -> None:
        while time.monotonic() < stop:
            t = time.perf_counter()
            try:
                reply = await client.post("/plans", json=plan_body, params=PLAN_QUERY)
                code: int | str = reply.status_code
            except httpx.HTTPError as exc:
                code = type(exc).__name__
            plans.append(1000 * (time.perf_counter() - t))
            codes[code] = codes.get(code, 0) + 1

    async with httpx.AsyncClient(
        base_url=base, timeout=120, limits=limits, headers=headers
    ) as client:
        await asyncio.gather(*(reader(client, k) for k in range(args.readers)),
                             *(submitter(client) for _ in range(args.submitters)))  # fmt: skip
    return {"reads": len(reads), "read_p50_ms": _q(reads, 0.5), "read_p99_ms": _q(reads, 0.99),
            "plans": len(plans), "plan_p99_ms": _q(plans, 0.99), "status_codes": codes}  # fmt: skip


def _q(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return round(ordered[min(len(ordered) - 1, int(q * len(ordered)))], 1)


def _table(rows: list[dict[str, Any]]) -> str:
    head = f"{'vehicles':>8} {'phase':>7} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'ticks':>6}"
    lines = [f"{head} {'HTTP p99 ms':>11}  (tick budget {TICK_BUDGET_MS:.0f} ms)"]
    for r in rows:
        for phase in ("idle", "loaded"):
            t = r[phase]
            http = r["http"]["read_p99_ms"] if phase == "loaded" else None
            lines.append(f"{r['vehicles']:>8} {phase:>7} {t['p50']!s:>7} {t['p99']!s:>7} "
                         f"{t['max']!s:>7} {t['ticks']:>6} {http!s:>11}")  # fmt: skip
    return "\n".join(lines)
