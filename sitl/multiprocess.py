"""A fleet split over K processes: one world each, consecutive system-id ranges.

Each child is an ordinary single-process fleet (``python -m sitl`` with the
parent's arguments plus its own ``-n`` and ``--sysid-start``), so ports
(base port + system id) and spawn points (derived from the system id) stay
exactly what one process would use. The parent relays the children's log
lines, announces the fleet once every child is up, forwards stop signals,
and never leaves a child behind: a child still running after the grace
period is killed, and each child also gets SIGTERM from the kernel should
the parent die first (Linux).
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType
from typing import IO

logger = logging.getLogger("sitl")

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
STOP_GRACE_S = 10.0
"""How long children get to stop after a forwarded signal before they are killed [s]."""
_PR_SET_PDEATHSIG = 1


def split(vehicles: int, sysid_start: int, processes: int) -> list[tuple[int, int]]:
    """(first system id, vehicle count) per process: consecutive ranges, sizes within one.

    Raises:
        ValueError: Fewer vehicles than processes, or no process.
    """
    if processes < 1:
        raise ValueError(f"need at least one process, got {processes}")
    if vehicles < processes:
        raise ValueError(f"{vehicles} vehicles cannot be split over {processes} processes")
    base, extra = divmod(vehicles, processes)
    out, start = [], sysid_start
    for k in range(processes):
        n = base + (1 if k < extra else 0)
        out.append((start, n))
        start += n
    return out


def child_argv(argv: Sequence[str], sysid_start: int, vehicles: int) -> list[str]:
    """The command line of one child: the parent's options, then its own range (last wins)."""
    return [sys.executable, "-m", "sitl", *argv, "--processes", "1", "--sysid-start",
            str(sysid_start), "--vehicles", str(vehicles)]  # fmt: skip


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent goes (Linux prctl; no-op elsewhere)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


class ProcessFleet:
    """Runs and supervises the children of one split fleet.

    Args:
        argv: The parent's own arguments (without the program name).
        ranges: (first system id, vehicle count) per child, from `split`.
    """

    def __init__(self, argv: Sequence[str], ranges: Sequence[tuple[int, int]]) -> None:
        self.argv = list(argv)
        self.ranges = list(ranges)
        self.children: list[subprocess.Popen[str]] = []
        self.received: int | None = None
        """The stop signal that arrived, if any."""
        self._up = 0
        self._lock = threading.Lock()
        self._changed = threading.Event()
        self._relays: list[threading.Thread] = []

    def on_signal(self, signum: int, _frame: FrameType | None = None) -> None:
        """Signal handler: remember the first signal and pass it on to every child."""
        if self.received is None:
            self.received = signum
            logger.info("signal %d: stopping %d processes", signum, len(self.children))
        for child in self.children:
            if child.poll() is None:
                try:
                    child.send_signal(signum)
                except ProcessLookupError:
                    pass
        self._changed.set()

    def start(self) -> None:
        """Start every child; each one's stderr is relayed line by line."""
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        for first, n in self.ranges:  # every child before any thread (preexec_fn and threads)
            if self.received is not None:
                break
            self.children.append(subprocess.Popen(
                child_argv(self.argv, first, n), stdin=subprocess.DEVNULL,
                stderr=subprocess.PIPE, text=True, env=env, preexec_fn=_die_with_parent,
            ))  # fmt: skip
        for child in self.children:
            assert child.stderr is not None
            relay = threading.Thread(target=self._relay, args=(child.stderr,), daemon=True)
            relay.start()
            self._relays.append(relay)

    def _relay(self, stream: IO[str]) -> None:
        """Copy a child's log to ours; keeps draining even if ours is gone (a full pipe
        would block the child)."""
        for line in stream:
            try:
                sys.stderr.write(line)
            except (OSError, ValueError):
                pass
            if " vehicles up: " in line:
                with self._lock:
                    self._up += 1
                    if self._up == len(self.ranges):
                        total = sum(n for _, n in self.ranges)
                        first, _ = self.ranges[0]
                        logger.info("%d vehicles up in %d processes: sysids %d..%d", total,
                                    len(self.ranges), first, first + total - 1)  # fmt: skip
        self._changed.set()

    def wait(self) -> int:
        """Until a signal or a child's exit; then stop the rest. The exit code."""
        while self.received is None and all(c.poll() is None for c in self.children):
            self._changed.wait(0.2)
            self._changed.clear()
        if self.received is None:
            failed = [c.returncode for c in self.children if c.poll() not in (None, 0)]
            for child in self.children:
                if child.poll() is None:
                    child.send_signal(signal.SIGTERM)
        codes = self._reap()
        if self.received is not None:
            return 128 + self.received
        return failed[0] if failed else max(codes, default=0)

    def _reap(self) -> list[int]:
        deadline = time.monotonic() + STOP_GRACE_S
        codes = []
        for child in self.children:
            try:
                codes.append(child.wait(timeout=max(0.0, deadline - time.monotonic())))
            except subprocess.TimeoutExpired:
                logger.warning("process %d did not stop in %.0f s: killed", child.pid,
                               STOP_GRACE_S)  # fmt: skip
                child.kill()
                codes.append(child.wait())
        for relay in self._relays:
            relay.join(timeout=2.0)
        return codes


def run(argv: Sequence[str], vehicles: int, sysid_start: int, processes: int) -> int:
    """Run the fleet split over `processes` children until signalled or they end."""
    fleet = ProcessFleet(argv, split(vehicles, sysid_start, processes))
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {s: signal.signal(s, fleet.on_signal) for s in STOP_SIGNALS}
    try:
        if fleet.received is None:
            fleet.start()
        return fleet.wait()
    finally:
        for child in fleet.children:  # never leave a child behind, whatever happened
            if child.poll() is None:
                child.kill()
                child.wait()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
