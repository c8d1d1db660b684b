"""The worker pools: spawned processes (or Ray workers) for evaluation tasks and training rollouts.

:class:`WorkerPool` (the ``local`` backend) wraps a ``spawn`` :class:`~concurrent.futures.ProcessPoolExecutor` whose
workers

* import the given modules first (so policies they register exist in the worker),
* run torch with a fixed intra-op thread count (one by default: the decision graphs are small,
  and oversubscribed threads on a 2-core machine cost an order of magnitude),
* exit when their parent dies (``PR_SET_PDEATHSIG`` on Linux, and a watchdog thread elsewhere),
  so a killed ``train`` or ``eval`` leaves no orphans.

On an exception or an interrupt in the parent, :meth:`WorkerPool.close` cancels what has not
started and terminates the workers instead of waiting for them. With ``workers=0`` everything
runs in the calling process (same results: tasks never depend on the worker they run on).

:class:`RayPool` (the ``ray`` backend) has the same interface and runs the tasks on a Ray cluster: a
local one it starts (``num_cpus``), or an existing one (``address``). Ray is an optional extra,
imported only when a :class:`RayPool` connects.

Both pools can report a failed task as a :class:`TaskFailure` instead of raising
(``unordered(..., failures=True)``), so that a caller can retry it and name what failed.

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
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, Sequence

__all__ = ["WorkerPool", "RayPool", "TaskFailure", "BackendUnavailable", "BACKENDS", "RAY_INSTALL_HINT",
           "check_backend", "import_ray", "set_torch_threads", "install_sigterm_as_interrupt"]

#: where tasks run: ``local`` (spawned processes, :class:`WorkerPool`) or ``ray`` (:class:`RayPool`)
BACKENDS = ("local", "ray")
#: how to get the optional Ray dependency
RAY_INSTALL_HINT = 'pip install -e ".[ray]"'


class BackendUnavailable(RuntimeError):
    """The ``ray`` backend was asked for where Ray is not installed."""


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised (``died`` False) or whose worker process died (``died`` True)."""

    index: int
    error: str
    died: bool = False


def check_backend(backend, address, backend_name: str = "backend", address_name: str = "address") -> None:
    """Raise ``ValueError`` (naming the option) unless ``backend`` is one of :data:`BACKENDS` and
    ``address`` is None or, with ``backend="ray"``, ``auto``, ``ray://host:port`` or ``host:port``."""
    if backend not in BACKENDS:
        raise ValueError(f"{backend_name} {backend!r}: choose one of {', '.join(BACKENDS)}")
    if address is None:
        return
    if backend != "ray":
        raise ValueError(f"{address_name} {address!r}: an address is for the ray backend only")
    if not isinstance(address, str) or not address:
        raise ValueError(f"{address_name} {address!r}: give auto, ray://host:port or host:port")
    if address == "auto":
        return
    rest = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = rest.rpartition(":")
    if not sep or not host or "/" in rest or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"{address_name} {address!r}: give auto, ray://host:port or host:port (port 1-65535)")


def import_ray():
    """The ``ray`` module, or :class:`BackendUnavailable` naming the fix where it is not installed."""
    try:
        import ray  # lazy: Ray is an optional extra (and a heavy import), needed only by the ray backend
    except ImportError:
        raise BackendUnavailable(f"the ray backend needs Ray, which is not installed: {RAY_INSTALL_HINT}") from None
    return ray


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


class _Pool:
    """What both pools share: :meth:`map` over their ``unordered(fn, items)``."""

    def map(self, fn: Callable, args: Iterable[tuple]) -> list:
        """``[fn(*a) for a in args]``, run on the workers, in order."""
        items = list(args)
        out: list = [None] * len(items)
        for i, res in self.unordered(fn, items):
            out[i] = res
        return out


class WorkerPool(_Pool):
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

    @property
    def slots(self) -> int:
        """How many tasks run at once."""
        return max(1, self.workers)

    def put(self, obj):
        """``obj`` as a task argument shared by several tasks (itself here; see :meth:`RayPool.put`)."""
        return obj

    def unordered(self, fn: Callable, args: Iterable[tuple], failures: bool = False) -> Iterator[tuple[int, object]]:
        """``(index, fn(*args[index]))`` as each task finishes (in order when ``workers`` is 0).

        ``failures``: a task that raises an ``Exception`` yields a :class:`TaskFailure` in place of
        its result (the others go on); without it the exception propagates. A dead worker breaks
        the whole process pool: that always raises."""
        items = list(args)
        if self.workers <= 0:
            for i, a in enumerate(items):
                try:
                    res = fn(*a)
                except Exception as exc:
                    if not failures:
                        raise
                    res = TaskFailure(i, f"{type(exc).__name__}: {exc}")
                yield i, res
            return
        ex = self._executor()
        futs = {ex.submit(fn, *a): i for i, a in enumerate(items)}
        try:
            for fut in as_completed(futs):
                try:
                    res = fut.result()
                except BrokenProcessPool:
                    raise
                except Exception as exc:
                    if not failures:
                        raise
                    res = TaskFailure(futs[fut], f"{type(exc).__name__}: {exc}")
                yield futs[fut], res
        except BaseException:
            self.close(terminate=True)
            raise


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


# ---------------------------------------------------------------------------------------------- Ray
def _ray_setup(modules: tuple[str, ...], torch_threads: int) -> None:
    """What a Ray worker does before a task: the same as a spawned worker's initializer."""
    for mod in modules:
        if mod and mod != "__main__":
            importlib.import_module(mod)
    set_torch_threads(torch_threads)


def _ray_call(modules: tuple[str, ...], torch_threads: int, fn: Callable, *args):
    """One task on a Ray worker (a process Ray reuses for later tasks, so caches in it persist)."""
    _ray_setup(modules, torch_threads)
    return fn(*args)


class _RayActor:
    """A long-lived Ray worker (an actor): its process keeps what tasks cache (envs, networks)."""

    def __init__(self, modules: tuple[str, ...], torch_threads: int):
        self.modules, self.torch_threads = modules, torch_threads
        _ray_setup(modules, torch_threads)

    def call(self, fn: Callable, *args):
        set_torch_threads(self.torch_threads)  # unpickling fn may have loaded torch just now
        return fn(*args)

    def pid(self) -> int:
        return os.getpid()


def _blas_env() -> dict[str, str]:
    """The BLAS thread settings of this process, for the Ray workers.

    Ray sets ``OMP_NUM_THREADS`` to a task's CPUs (1) where the driver did not set it, while a
    spawned local worker runs OpenBLAS with a thread per core; and OpenBLAS's one-thread kernels
    round differently from its threaded ones (the scenario generator's Cholesky factor and
    products differ in the last bits). So the workers get the settings a local worker has: this
    process's, or one thread per core of this machine where none is set."""
    env = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS") if k in os.environ}
    if "OMP_NUM_THREADS" not in env:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        env["OMP_NUM_THREADS"] = str(cores)
    return env


def _describe(ray, exc: BaseException) -> tuple[str, bool]:
    """(one line on a Ray failure, whether its worker died)."""
    if isinstance(exc, ray.exceptions.RayTaskError):
        cause = getattr(exc, "cause", None)
        if cause is not None:
            return f"{type(cause).__name__}: {cause}", False
        return str(exc).strip().splitlines()[-1], False
    return f"its worker process died ({type(exc).__name__})", True


class RayPool(_Pool):
    """The tasks on Ray workers; the interface of :class:`WorkerPool`.

    Connects on first use: to ``address`` (``auto``, ``ray://host:port`` or ``host:port``) when
    given, else to the Ray this process already initialised, else to a local Ray it starts with
    ``num_cpus`` CPUs (and shuts down on :meth:`close`). Every task asks for one CPU, so the
    cluster's CPUs (:attr:`slots`) are the tasks that run at once.

    Args:
        num_cpus: CPUs of the local Ray this pool starts (ignored when it connects to a running one).
        address: the cluster to connect to; None: a local Ray.
        modules: modules every worker imports first (e.g. those that register policies).
        torch_threads: torch intra-op threads in the workers (applied once torch is loaded).
        actors: run the tasks on :attr:`slots` actors (task ``i`` on actor ``i % slots``) rather
            than as stateless tasks: what a worker caches between calls stays with it.
    """

    def __init__(self, num_cpus: int | None = None, address: str | None = None, modules: Sequence[str] = (),
                 torch_threads: int = 1, actors: bool = False):
        self.num_cpus = None if num_cpus is None else max(1, int(num_cpus))
        self.address = address
        self.modules = tuple(modules)
        self.torch_threads = int(torch_threads)
        self.use_actors = bool(actors)
        self._ray = None
        self._started = False
        self._remote = None
        self._actors: list = []
        self._pending: list = []

    def _connect(self):
        if self._ray is not None:
            return self._ray
        ray = import_ray()
        if not ray.is_initialized():
            if self.address is not None:
                ray.init(address=self.address)  # a cluster's own settings (Ray Client takes few arguments)
            elif os.environ.get("RAY_ADDRESS"):  # ray.init() would join that cluster: no local CPU count then
                ray.init(include_dashboard=False, log_to_driver=False)
            else:
                ray.init(num_cpus=self.num_cpus, include_dashboard=False, log_to_driver=False)
            self._started = True
        self._ray = ray
        # every retry is the caller's decision (it knows what a task was): Ray retries nothing itself
        self._remote = ray.remote(num_cpus=1, max_retries=0, runtime_env={"env_vars": _blas_env()})(_ray_call)
        return ray

    @property
    def slots(self) -> int:
        """The cluster's CPUs: how many tasks run at once (connects)."""
        ray = self._connect()
        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def put(self, obj):
        """``obj`` in Ray's object store, once: a task argument shared by several tasks (they get the value)."""
        return self._connect().put(obj)

    def _start_actors(self):
        ray = self._connect()
        if not self._actors:
            cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0, runtime_env={"env_vars": _blas_env()})(_RayActor)
            self._actors = [cls.remote(self.modules, self.torch_threads) for _ in range(self.slots)]
        return self._actors

    def worker_pids(self) -> set[int]:
        """Process ids of the actors (empty for stateless tasks: Ray picks their processes)."""
        if not self._actors:
            return set()
        return set(self._ray.get([a.pid.remote() for a in self._actors]))

    def unordered(self, fn: Callable, args: Iterable[tuple], failures: bool = False) -> Iterator[tuple[int, object]]:
        """``(index, fn(*args[index]))`` as each task finishes.

        ``failures``: a task that raises, or whose worker dies, yields a :class:`TaskFailure` in
        place of its result (the others go on); without it the task's exception propagates (Ray's
        own error where its worker died)."""
        items = list(args)
        if not items:
            return
        ray = self._connect()
        if self.use_actors:
            actors = self._start_actors()
            refs = {actors[i % len(actors)].call.remote(fn, *a): i for i, a in enumerate(items)}
        else:
            refs = {self._remote.remote(self.modules, self.torch_threads, fn, *a): i for i, a in enumerate(items)}
        self._pending = list(refs)
        try:
            while self._pending:
                done, self._pending = ray.wait(self._pending, num_returns=1)
                for ref in done:
                    i = refs[ref]
                    try:
                        res = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        if not failures:
                            cause = getattr(exc, "cause", None) if isinstance(exc, ray.exceptions.RayTaskError) else None
                            raise (cause if isinstance(cause, Exception) else exc) from None
                        text, died = _describe(ray, exc)
                        res = TaskFailure(i, text, died)
                        if died and self.use_actors:  # a dead actor takes no more tasks
                            raise RuntimeError(f"a Ray rollout worker died: {text}") from None
                    yield i, res
        except BaseException:
            self._cancel()
            raise


    def _cancel(self) -> None:
        if self._ray is None:
            return
        for ref in self._pending:
            try:
                self._ray.cancel(ref, force=not self.use_actors)  # actor tasks cannot be forced
            except Exception:  # already finished, or its worker is gone
                pass
        self._pending = []

    def close(self, terminate: bool = False) -> None:
        """Release the actors (and shut down the Ray this pool started); ``terminate`` cancels running tasks."""
        if self._ray is None:
            return
        if terminate:
            self._cancel()
        for a in self._actors:
            try:
                self._ray.kill(a)
            except Exception:
                pass
        self._actors = []
        if self._started:
            self._ray.shutdown()
        self._ray, self._remote, self._started = None, None, False

    def __enter__(self) -> "RayPool":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(terminate=exc_type is not None)
