"""workers: the one worker pool (spawned processes, or in-process with workers=0) and torch threads."""

from __future__ import annotations

import multiprocessing as mp
import operator
import os
import subprocess
import sys
import time
import types

import pytest

from marl_restore.workers import WorkerPool, set_torch_threads


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _wait_dead(pids, timeout_s=10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def test_in_process_map_and_unordered():
    pool = WorkerPool(0)
    assert pool.map(pow, [(2, i) for i in range(10)]) == [2 ** i for i in range(10)]
    assert list(pool.unordered(operator.mul, [(1, 2), (3, 4), (5, 6)])) == [(0, 2), (1, 12), (2, 30)]
    assert pool.map(os.getpid, [(), ()]) == [os.getpid()] * 2  # really in this process
    assert pool.map(pow, []) == []
    pool.close()  # nothing to close
    with pytest.raises(ValueError):
        pool.map(int, [("1",), ("x",)])


def test_spawned_pool_ordered_map_unordered_and_the_same_results_as_in_process():
    args = [(3, i, 1_000_003) for i in range(40)]
    expected = WorkerPool(0).map(pow, args)
    with WorkerPool(2) as pool:
        assert pool.map(pow, args) == expected                        # in order
        got = dict(pool.unordered(pow, args))                        # as they finish: every index once
        assert sorted(got) == list(range(len(args))) and [got[i] for i in range(len(args))] == expected
        pids = set(pool.map(os.getpid, [()] * 8))
        assert os.getpid() not in pids and 1 <= len(pids) <= 2
    with WorkerPool(1) as one:                                       # workers=1 equals workers=0
        assert one.map(pow, args) == expected
        assert one.map(os.getpid, [()]) != [os.getpid()]


def test_a_task_exception_propagates_and_the_workers_are_terminated():
    pool = WorkerPool(2)
    pids = set(pool.map(os.getpid, [()] * 6))
    assert pids and all(_alive(p) for p in pids)
    with pytest.raises(ValueError, match="invalid literal"):
        pool.map(int, [("1",), ("2",), ("x",), ("4",)])
    assert pool._ex is None                                          # closed
    assert _wait_dead(pids)
    # the pool can be used again (a fresh executor)
    assert pool.map(operator.add, [(1, 2)]) == [3]
    pool.close()


def test_an_exception_in_the_with_block_terminates_the_workers():
    with pytest.raises(RuntimeError, match="boom"):
        with WorkerPool(2) as pool:
            pids = set(pool.map(os.getpid, [()] * 4))
            raise RuntimeError("boom")
    assert _wait_dead(pids)


def test_terminating_a_pool_spares_other_child_processes():
    other = mp.get_context("spawn").Process(target=time.sleep, args=(30,), daemon=True)
    other.start()
    try:
        with pytest.raises(ValueError):
            WorkerPool(1).map(int, [("x",)])
        time.sleep(0.2)
        assert other.is_alive()
    finally:
        other.terminate()
        other.join(5)


FAKE_TORCH = """
import sys
_threads = 8


def get_num_threads():
    return _threads


def set_num_threads(n):
    global _threads
    _threads = n


sys.modules["torch"] = sys.modules[__name__]
"""
#: evaluated in a worker: torch's thread count there, or None where torch is not loaded (never imports it)
WORKER_THREADS = "getattr(__import__('sys').modules.get('torch'), 'get_num_threads', lambda: None)()"


def test_workers_import_modules_first_and_set_torch_threads(tmp_path, monkeypatch):
    # a stand-in torch (importing the real one in a spawned worker costs seconds): a module that
    # registers itself as sys.modules["torch"] in the worker that imports it
    (tmp_path / "fake_torch_for_workers.py").write_text(FAKE_TORCH)
    monkeypatch.syspath_prepend(str(tmp_path))  # spawned workers start with this sys.path
    with WorkerPool(1, modules=("fake_torch_for_workers",), torch_threads=3) as pool:
        assert pool.map(eval, [(WORKER_THREADS,)]) == [3]   # imported first, then its threads set
    with WorkerPool(1, torch_threads=3) as pool:
        assert pool.map(eval, [(WORKER_THREADS,)]) == [None]  # no torch in the worker: nothing imported


def test_set_torch_threads_only_acts_when_torch_is_loaded(monkeypatch):
    code = ("import sys; from marl_restore.workers import set_torch_threads; set_torch_threads(3); "
            "assert 'torch' not in sys.modules, 'set_torch_threads imported torch'")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    # loaded (a stand-in here; the real torch has the same two calls): set, and only when it differs
    calls = []
    fake = types.SimpleNamespace(get_num_threads=lambda: 4, set_num_threads=calls.append)
    monkeypatch.setitem(sys.modules, "torch", fake)
    set_torch_threads(4)
    assert calls == []
    set_torch_threads(2.0)
    assert calls == [2] and isinstance(calls[0], int)


def test_sigterm_becomes_keyboard_interrupt():
    code = ("import os, signal\nfrom marl_restore.workers import install_sigterm_as_interrupt\n"
            "install_sigterm_as_interrupt()\ntry:\n    os.kill(os.getpid(), signal.SIGTERM)\n"
            "    import time; time.sleep(5)\nexcept KeyboardInterrupt:\n    print('interrupted')\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "interrupted", res.stderr
