"""Training memory soak: RSS of a ``marl-restore train`` run (learner and rollout workers) over time.

Starts ``marl-restore train`` (default settings on ``--feeder``/``--crews``, ``--updates`` large)
in a fresh run folder, samples every ``--every`` seconds the resident set (VmRSS) and peak
(VmHWM) of the learner and of each of its worker processes from ``/proc``, stops it with SIGTERM
after ``--minutes``, and prints the samples of the first and last minutes and the growth. Run
with ``--old PATH`` to soak an earlier checkout instead.

    taskset -c 0,1 python benchmarks/bench_soak_train.py --minutes 30 --feeder ieee123 --crews 10-14
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _status(pid: int) -> dict:
    out = {}
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                k, _, v = line.partition(":")
                if k in ("VmRSS", "VmHWM"):
                    out[k] = int(v.split()[0]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        pass
    return out


def _children(pid: int) -> list[int]:
    kids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    if int(fh.read().rsplit(")", 1)[1].split()[1]) == pid:
                        kids.append(int(d))
            except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
                pass
    return kids


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--every", type=float, default=20.0, help="seconds between samples")
    p.add_argument("--feeder", default="ieee123")
    p.add_argument("--crews", default="12")
    p.add_argument("--old", help="soak this checkout instead (its folder holding marl_restore/)")
    p.add_argument("--extra", nargs="*", default=[], help="further marl-restore train options")
    args = p.parse_args(argv)
    env = dict(os.environ)
    if args.old:
        env["PYTHONPATH"] = str(Path(args.old).resolve()) + os.pathsep + env.get("PYTHONPATH", "")
    out = Path(tempfile.mkdtemp()) / "soak"
    cmd = [sys.executable, "-c", "from marl_restore.cli import main; main()", "train", "--feeder", args.feeder,
           "--crews", args.crews, "--updates", "100000", "--out", str(out), *args.extra]
    proc = subprocess.Popen(cmd, env=env, cwd=tempfile.gettempdir(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    samples = []
    try:
        while time.time() - t0 < 60 * args.minutes and proc.poll() is None:
            time.sleep(args.every)
            learner = _status(proc.pid)
            workers = [_status(k) for k in _children(proc.pid)]
            workers = [w for w in workers if w]
            samples.append((time.time() - t0, learner, workers))
            print(f"{samples[-1][0] / 60:6.1f} min  learner RSS {learner.get('VmRSS', 0):7.1f} MB "
                  f"(peak {learner.get('VmHWM', 0):7.1f})  workers RSS "
                  + " ".join(f"{w.get('VmRSS', 0):.0f}" for w in workers) + " MB"
                  + "  (peaks " + " ".join(f"{w.get('VmHWM', 0):.0f}" for w in workers) + ")", flush=True)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
    if proc.returncode not in (None, 0, 130, -signal.SIGTERM, 2) and proc.stderr:
        print(proc.stderr.read()[-2000:])
    if len(samples) >= 2:
        first = [s for s in samples if s[0] <= samples[0][0] + 60]
        last = [s for s in samples if s[0] >= samples[-1][0] - 60]

        def tot(ss, key):
            return max(s[1].get(key, 0) + sum(w.get(key, 0) for w in s[2]) for s in ss)

        print(f"\nfirst minute: learner+workers RSS {tot(first, 'VmRSS'):.0f} MB, peak {tot(first, 'VmHWM'):.0f} MB; "
              f"last minute: RSS {tot(last, 'VmRSS'):.0f} MB, peak {tot(last, 'VmHWM'):.0f} MB "
              f"({samples[-1][0] / 60:.1f} min, load {' '.join(f'{x:.2f}' for x in os.getloadavg())})")
    updates = len(list((out / "tb").glob("*"))) if (out / "tb").exists() else 0
    print(f"run folder {out} (tb files: {updates})")


if __name__ == "__main__":
    main()
