"""Size and load time of the HTML replay viewer for a 7-day IEEE 123-bus episode with 12 crews.

Records one test-split storm that keeps the crews busy for the whole 168-hour horizon, with
``greedy-value`` and with the shipped ``mappo`` policy (so that action probabilities and values are
in the file), writes the viewer of each and the side-by-side comparison, and prints each file's
size and its load time in headless Chromium: from navigation start to the ``data-ready`` flag the
page sets after its first draw (``window.viewerReadyMs``), the median and the worst of a few fresh
loads. The acceptance is under 5 MB and under 2 s. ``--screenshot`` also saves a PNG of the viewer
(the one in ``docs/viewer.png`` comes from here).

    python benchmarks/bench_viewer.py [--seed 2000007 --family shifted] [--screenshot docs/viewer.png]

Needs Debian's ``chromium`` and ``chromium-driver`` and selenium (the ``test`` extra).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from marl_restore.envs import EnvConfig, env as make_env
from marl_restore.policies import make_policy
from marl_restore.replay import load_replay, record_episode
from marl_restore.replay.viewer import build_viewer, write_viewer
from marl_restore.sim import SimConfig

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--window-size=1400,1000")
LIMIT_MB, LIMIT_S = 5.0, 2.0
console = Console(width=120)


def record(method: str, args, out: Path) -> Path:
    cfg = EnvConfig(feeder="ieee123", family=args.family, split="test",
                    sim=SimConfig(n_crews=12, horizon_h=args.horizon_h))
    e = make_env(config=cfg)
    with Progress(TextColumn(f"[bold]recording {method}[/]"), BarColumn(), TextColumn("{task.completed:.0f} / "
                  "{task.total:.0f} h"), TimeElapsedColumn(), console=console, transient=True) as prog:
        task = prog.add_task(method, total=args.horizon_h)
        _, path = record_episode(e, make_policy(method), out / f"{method}.jsonl", method,
                                 options={"scenario_seed": args.seed, "family": args.family},
                                 on_step=lambda t: prog.update(task, completed=t))
    return path


def chromium():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tempfile.mkdtemp(prefix='bench-viewer-')}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)


def load_ms(driver, html: Path) -> float:
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get("about:blank")
    driver.get(html.resolve().as_uri())
    WebDriverWait(driver, 30).until(lambda d: d.execute_script("return document.documentElement.dataset.ready"))
    errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    if errors:
        raise RuntimeError(f"{html}: console errors: {errors}")
    return float(driver.execute_script("return window.viewerReadyMs"))


def screenshot(driver, html: Path, png: Path, rep) -> None:
    """The viewer at a busy time with a learned policy's decision record open."""
    from selenium.webdriver.common.by import By

    d = rep.decisions
    row = d[d["kind"] == "repair"].iloc[len(d[d["kind"] == "repair"]) // 3]
    load_ms(driver, html)
    driver.execute_script("window.viewer.seek(arguments[0])", float(row["t_h"]) + 0.05)
    crew = int(str(row["crew"]).rsplit("_", 1)[-1])
    el = driver.find_element(By.ID, f"p0-crew-{crew}")
    driver.execute_script("arguments[0].click()", el)
    driver.set_window_size(1400, 1000)
    frame = 1000 - int(driver.execute_script("return window.innerHeight"))  # the window is taller than its page
    height = int(driver.execute_script("return document.documentElement.scrollHeight"))
    driver.set_window_size(1400, min(height + frame, 4000))
    driver.execute_script("window.scrollTo(0, 0)")
    png.parent.mkdir(parents=True, exist_ok=True)
    driver.save_screenshot(str(png))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="shifted", help="scenario family (default shifted: a long restoration)")
    ap.add_argument("--seed", type=int, default=2000007, help="test-split scenario seed")
    ap.add_argument("--horizon-h", type=float, default=168.0)
    ap.add_argument("--loads", type=int, default=5, help="fresh page loads timed per file")
    ap.add_argument("--out-dir", type=Path, default=Path("runs/bench_viewer"))
    ap.add_argument("--screenshot", type=Path, default=None, help="also save a PNG of the mappo viewer here")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)  # small graphs: more threads only contend on 2 cores
    args.out_dir.mkdir(parents=True, exist_ok=True)
    replays = {m: record(m, args, args.out_dir) for m in ("greedy-value", "mappo")}
    reps = {m: load_replay(p) for m, p in replays.items()}
    for m, rep in reps.items():
        console.print(f"{m}: {len(rep.decisions)} decisions, {len(rep.events)} events, "
                      f"{rep.summary['hours']:.1f} h, ENS {rep.summary['ens_mwh']:.1f} MWh, "
                      f"replay {replays[m].stat().st_size / 1e6:.2f} MB")
    pages = {}
    for name, files in (("greedy-value", [replays["greedy-value"]]), ("mappo", [replays["mappo"]]),
                        ("side by side", [replays["greedy-value"], replays["mappo"]])):
        t0 = time.perf_counter()
        build_viewer(files)
        build_s = time.perf_counter() - t0
        out = write_viewer(files, args.out_dir / f"{name.replace(' ', '_')}.html")
        pages[name] = (out, build_s)
    driver = chromium()
    try:
        t = Table(title=f"Viewer of ieee123, K=12, {args.family} seed {args.seed}, {args.horizon_h:.0f} h "
                        f"(limits: {LIMIT_MB:.0f} MB, {LIMIT_S:.0f} s)")
        for c in ("viewer", "HTML (MB)", "built in (s)", "load median (ms)", "load worst (ms)", "within limits"):
            t.add_column(c, justify="left" if c == "viewer" else "right")
        ok_all = True
        for name, (html, build_s) in pages.items():
            times = [load_ms(driver, html) for _ in range(args.loads)]
            mb = html.stat().st_size / 1e6
            ok = mb < LIMIT_MB and max(times) < 1000 * LIMIT_S
            ok_all &= ok
            t.add_row(name, f"{mb:.2f}", f"{build_s:.2f}", f"{statistics.median(times):.0f}", f"{max(times):.0f}",
                      "yes" if ok else "[red]NO[/]")
        console.print(t)
        if args.screenshot is not None:
            screenshot(driver, pages["mappo"][0], args.screenshot, reps["mappo"])
            console.print(f"screenshot written to {args.screenshot}")
    finally:
        driver.quit()
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
