"""Side-by-side benchmarks: run this script's ``--child`` mode with another checkout on the path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


def run_child(script: str, path: str | None, argv: list[str]) -> dict:
    """Run ``script --child *argv`` with ``path`` (a checkout holding ``marl_restore/``; None: this
    one) first on ``PYTHONPATH``; the child's last stdout line is its JSON result."""
    env = dict(os.environ)
    if path is not None:
        env["PYTHONPATH"] = str(Path(path).resolve()) + os.pathsep + env.get("PYTHONPATH", "")
    res = subprocess.run([sys.executable, script, "--child", *argv], env=env, capture_output=True, text=True)
    if res.returncode:
        raise RuntimeError(f"child {argv} (PYTHONPATH={path}) failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])
