"""One thread that does every database write, in order, off the event loop.

The control tick shares the event loop with the API; a SQLite commit (an fsync)
on it would stall the tick. Writes are queued here and done in submission
order by one thread, so the database sees them as the loop made them.
:meth:`StoreWriter.flush` waits until everything queued so far is written.
"""

from __future__ import annotations

import asyncio
import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future, InvalidStateError
from contextlib import suppress
from typing import Any

log = logging.getLogger(__name__)

_Job = tuple[Callable[..., Any], tuple[Any, ...], "Future[None] | None"]


class StoreWriter:
    """A FIFO of database writes served by one thread."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[_Job | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="store-writer", daemon=True)
        self._thread.start()
        self.written = 0
        self.failed = 0

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        """Queue ``fn(*args)``; never blocks."""
        self._queue.put((fn, args, None))

    async def flush(self) -> None:
        """Return once every write queued before this call is done."""
        done: Future[None] = Future()
        self._queue.put((lambda: None, (), done))
        await asyncio.wrap_future(done)

    @property
    def pending(self) -> int:
        """Writes queued and not yet done."""
        return self._queue.qsize()

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, then stop the thread (bounded wait)."""
        self._queue.put(None)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.warning("store writer still busy after %.0f s (%d queued)", timeout_s, self.pending)

    def _run(self) -> None:
        while (job := self._queue.get()) is not None:
            fn, args, done = job
            try:
                fn(*args)
                self.written += 1
            except Exception:
                self.failed += 1
                log.exception("database write %s failed", getattr(fn, "__name__", fn))
            if done is not None:
                with suppress(InvalidStateError):  # that flush was cancelled meanwhile
                    done.set_result(None)
