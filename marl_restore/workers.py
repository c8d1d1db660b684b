"""The one worker pool: spawned processes for evaluation tasks and training rollouts.

:class:`WorkerPool` wraps a ``spawn`` :class:`~concurrent.futures.ProcessPoolExecutor` whose
workers

* import the given modules first (so policies they register exist in the worker),
* run torch with a fixed intra-op thread count (one by default: the decision graphs are small,
  and oversubscribed threads on a 2-core machine cost an order of magnitude),
* exit when their parent dies (``PR_SET_PDEATHSIG`` on Linux, and a watchdog thread elsewhere),
  so a killed ``train`` or ``eval`` leaves no orphans.

On an exception or an interrupt in the parent, :meth:`WorkerPool.close` cancels what has not
started and terminates the workers instead of waiting for them. With ``workers=0`` everything
runs in the calling process (same results: tasks never depend on the worker they run on).

Imports nothing from the rest of the package (it sits at the bottom of the layering).
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterable, Iterator, Sequence

__all__ = ["WorkerPool", "set_torch_threads", "install_sigterm_as_interrupt"]


def set_torch_threads(n: int) -> None:
    """Set torch's intra-op thread count, if torch is loaded in this process (never imports it)."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != int(n):
        torch.set_num_threads(int(n))


def install_sigterm_as_interrupt() -> None:
    """Handle SIGTERM like Ctrl-C (``KeyboardInterrupt``), so cleanup code runs on ``kill``."""
    def _raise(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise)


def _die_with_parent(parent_pid: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            import ctypes  # lazy: only where the Linux call exists

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(1.0)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _init_worker(parent_pid: int, modules: tuple[str, ...], torch_threads: int, pids) -> None:
    pids.put(os.getpid())  # so that the parent can terminate exactly its own workers
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and terminates us
    for mod in modules:
        if mod and mod != "__main__":
            importlib.import_module(mod)
    set_torch_threads(torch_threads)


class WorkerPool:
    """``workers`` spawned processes (0: run in this process).

    Args:
        workers: number of worker processes.
        modules: modules every worker imports first (e.g. those that register policies).
        torch_threads: torch intra-op threads in the workers (applied once torch is loaded).
    """

    def __init__(self, workers: int, modules: Sequence[str] = (), torch_threads: int = 1):
        self.workers = int(workers)
        self.modules = tuple(modules)
        self.torch_threads = int(torch_threads)
        self._ex: ProcessPoolExecutor | None = None
        self._pids = None
        self._known_pids: set[int] = set()

    def _executor(self) -> ProcessPoolExecutor:
        if self._ex is None:
            ctx = mp.get_context("spawn")
            self._pids = ctx.SimpleQueue()
            self._ex = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_init_worker,
                                           initargs=(os.getpid(), self.modules, self.torch_threads, self._pids))
        return self._ex

    def worker_pids(self) -> set[int]:
        """Process ids of the workers started so far."""
        while self._pids is not None and not self._pids.empty():
            self._known_pids.add(int(self._pids.get()))
        return set(self._known_pids)

    def unordered(self, fn: Callable, args: Iterable[tuple]) -> Iterator[tuple[int, object]]:
        """``(index, fn(*args[index]))`` as each task finishes (in order when ``workers`` is 0)."""
        items = list(args)
        if self.workers <= 0:
            for i, a in enumerate(items):
                yield i, fn(*a)
            return
        ex = self._executor()
        futs = {ex.submit(fn, *a): i for i, a in enumerate(items)}
        try:
            for fut in as_completed(futs):
                yield futs[fut], fut.result()
        except BaseException:
            self.close(terminate=True)
            raise

    def map(self, fn: Callable, args: Iterable[tuple]) -> list:
        """``[fn(*a) for a in args]``, run on the workers, in order."""
        items = list(args)
        out: list = [None] * len(items)
        for i, res in self.unordered(fn, items):
            out[i] = res
        return out

    def close(self, terminate: bool = False) -> None:
        """Shut the workers down; ``terminate`` kills running tasks instead of waiting for them."""
        if self._ex is None:
            return
        pids = self.worker_pids()
        ex, self._ex = self._ex, None
        if not terminate:
            ex.shutdown(wait=True, cancel_futures=True)
        else:
            ex.shutdown(wait=False, cancel_futures=True)
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
            ex.shutdown(wait=True)  # reaps the terminated workers
        self._pids.close()
        self._pids, self._known_pids = None, set()

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(terminate=exc_type is not None)
