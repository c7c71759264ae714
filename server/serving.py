"""uvicorn's server with the stop signals ``swarmlink serve`` promises.

uvicorn handles SIGINT and SIGTERM only, and after a graceful shutdown it
raises the signal again under the handler it found, so a process that
inherited SIGINT ignored keeps running and one with the default SIGTERM dies
by the signal. This server also stops on SIGHUP, reports the signal as an exit
code instead, and calls ``on_stop`` on the event loop as soon as a signal
arrives, so the mission service stops arming vehicles before uvicorn's
graceful wait for open requests begins.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

import uvicorn

log = logging.getLogger(__name__)

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Server(uvicorn.Server):
    """A :class:`uvicorn.Server` stopped by SIGINT, SIGTERM or SIGHUP, whatever was inherited."""

    def __init__(self, config: uvicorn.Config, on_stop: Callable[[], None]) -> None:
        super().__init__(config)
        self._on_stop = on_stop
        self._loop: asyncio.AbstractEventLoop | None = None

    @contextmanager
    def capture_signals(self) -> Iterator[None]:
        """Our handlers while serving; the previous ones after, without re-raising the signal."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        self._loop = asyncio.get_running_loop()
        previous = {sig: signal.signal(sig, self.handle_exit) for sig in STOP_SIGNALS}
        try:
            yield
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        first = not self._captured_signals
        super().handle_exit(sig, frame)
        if first:
            log.info("%s: shutting down", signal.Signals(sig).name)
            if self._loop is not None:
                self._loop.call_soon_threadsafe(self._on_stop)

    def exit_code(self) -> int:
        """0, or 128 + the first stop signal received."""
        return 128 + self._captured_signals[0] if self._captured_signals else 0
