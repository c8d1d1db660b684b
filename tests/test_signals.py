"""Killing a run: SIGTERM is handled like Ctrl-C (finished work kept), and no worker outlives its parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def _workers_of(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and "spawn_main" in cmd:
            out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _start_eval(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    proc = subprocess.Popen([sys.executable, "-m", "marl_restore.cli", "eval", "--feeder", "ieee13", "--crews", "3",
                             "--methods", "greedy-value,random", "--scenarios", "300", "--workers", "2", "--out",
                             str(tmp_path / "out")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        workers = _workers_of(proc.pid)
        if len(workers) == 2 and (tmp_path / "out" / "results.partial.jsonl").is_file() and \
                len((tmp_path / "out" / "results.partial.jsonl").read_text().splitlines()) > 1:
            return proc, workers
        time.sleep(0.2)
    proc.kill()
    pytest.fail("the eval run did not start two workers and finish a chunk in 120 s")


def _gone(pids: list[int], timeout: float = 15.0) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.2)
    return False


def test_workers_die_with_a_killed_parent(tmp_path):
    proc, workers = _start_eval(tmp_path)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert _gone(workers), [p for p in workers if _alive(p)]


def test_sigterm_keeps_finished_episodes_and_stops_the_workers(tmp_path):
    proc, workers = _start_eval(tmp_path)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    assert _gone(workers)
    partial = tmp_path / "out" / "results.partial.jsonl"
    assert len(partial.read_text().splitlines()) > 1 and not (tmp_path / "out" / "results.csv").exists()
