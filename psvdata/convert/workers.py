"""Running frame jobs: in this process or in a pool of worker processes, and stopping on SIGINT / SIGTERM.

Workers are forked from a forkserver, take one torch thread each, keep freed memory for the next frame
(:func:`psvdata.memory.keep_freed_memory`, as the process itself does with one job), leave SIGINT to the
parent and exit by themselves when the parent dies (kill -9), so no process outlives a run.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from multiprocessing import get_context
from multiprocessing.connection import Connection
from typing import Any

from psvdata.convert.frame import FrameJob
from psvdata.convert.registry import CONVERTERS
from psvdata.memory import keep_freed_memory


def _pool_context() -> Any:
    """Workers forked from a forkserver that has imported the converter and torch once (not plain fork:
    the parent may already run torch threads)."""
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload(["psvdata.convert.runner", *CONVERTERS.values(), "psvdata.geometry.normals",
                                "psvdata.geometry.densify"])
    return ctx


class _OrphanQuiet:
    """A worker's stderr that goes quiet once the parent is gone: after a kill -9 nobody reads it, and the
    worker's last words would be the traceback of sending its result into the closed pipe."""

    def __init__(self, stream: Any, parent_alive: Connection) -> None:
        self._stream, self._parent_alive = stream, parent_alive

    def write(self, text: str) -> int:
        return len(text) if self._parent_alive.poll() else self._stream.write(text)  # readable = EOF

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _init_worker(parent_alive: Connection) -> None:
    """One torch thread; SIGINT left to the parent (it stops the pool); exit as soon as the parent is gone
    (``parent_alive`` reads EOF when the parent dies, even by kill -9), so no worker outlives it."""
    import torch

    torch.set_num_threads(1)
    keep_freed_memory()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.stderr = _OrphanQuiet(sys.stderr, parent_alive)

    def watch() -> None:
        try:
            parent_alive.recv()
        except (EOFError, OSError):
            pass
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


class ConvertInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a conversion; the frames finished are in ``index.partial.csv``."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}")


@contextmanager
def interruptible() -> Iterator[None]:
    """Within the block SIGINT and SIGTERM raise :class:`ConvertInterrupted` (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        raise ConvertInterrupted(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def run_jobs(work: Callable[[FrameJob], tuple[str, Any]], todo: list[FrameJob], jobs: int,
             stop: Callable[[], bool]) -> Iterator[tuple[FrameJob, str, Any]]:
    """``(job, *work(job))`` for the jobs of ``todo`` in order, in this process (``jobs`` 1) or in a pool of
    ``jobs`` workers with at most ``2 * jobs`` frames queued. Once ``stop()`` is true no new frame starts
    and the frames already started are still yielded. Closing the generator early (an exception in the
    caller, an interrupt) terminates the workers."""
    if jobs == 1 or len(todo) <= 1:
        keep_freed_memory()
        for job in todo:
            if stop():
                return
            yield (job, *work(job))
        return
    ctx = _pool_context()
    alive_r, alive_w = ctx.Pipe(duplex=False)
    pool = ctx.Pool(min(jobs, len(todo)), initializer=_init_worker, initargs=(alive_r,))
    alive_r.close()
    try:
        queue: deque[tuple[FrameJob, Any]] = deque()
        pending = iter(todo)
        while True:
            while not stop() and len(queue) < 2 * jobs and (job := next(pending, None)) is not None:
                queue.append((job, pool.apply_async(work, (job,))))
            if not queue:
                break
            job, result = queue.popleft()
            yield (job, *result.get())
        pool.close()
        pool.join()
    finally:
        pool.terminate()
        alive_w.close()
