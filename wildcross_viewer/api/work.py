"""Expensive work (on-demand annotation, truth scores, error views, thumbnails) runs here, in a pool of its
own with a bounded queue, so cheap routes (health, listings, flag writes) never wait behind it. The
shipped images' colouring and encoding has a pool of its own too: each is quick, but a team stepping
through frames asks for many at once, and they must neither wait behind an annotation nor be refused for
one. When a pool and its queue are full the request is answered 503 with Retry-After at once."""

from __future__ import annotations

import asyncio
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")


class Busy(Exception):
    """The pool and its queue are full: try again in ``retry_after`` seconds."""

    def __init__(self, retry_after: int):
        super().__init__(f"the server is busy with expensive requests: retry in {retry_after} s")
        self.retry_after = retry_after


class WorkPool:
    def __init__(self, threads: int | None = None, queue: int = 16, *, name: str = "api-work"):
        # One core is left to the event loop and the cheap routes' threads.
        self.threads = threads or max(1, (os.cpu_count() or 1) - 1)
        self.limit = self.threads + queue  # running plus waiting
        self._executor = ThreadPoolExecutor(self.threads, thread_name_prefix=name)
        self._taken = 0  # touched only on the event loop's thread: no lock needed

    @property
    def in_flight(self) -> int:
        return self._taken

    async def run(self, fn: Callable[[], T]) -> T:
        """``fn()`` in the pool; Busy when it is full."""
        if self._taken >= self.limit:
            raise Busy(retry_after=1)
        self._taken += 1
        try:
            return await asyncio.get_running_loop().run_in_executor(self._executor, fn)
        finally:
            self._taken -= 1

    def shutdown(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
