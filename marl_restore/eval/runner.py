"""Batch evaluation: every method on the same list of test scenarios, in parallel worker processes.

:func:`evaluate` runs each (method, scenario) pair once and returns one row per pair. Every method
sees exactly the same ``(seed, family)`` list (checked through each scenario's fingerprint column),
and rows are sorted by method order then scenario order, so a configuration gives the same frame
whatever the worker count (up to the wall-clock policy timing columns, :data:`TIMING_COLUMNS`).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from datetime import datetime, timezone
from pathlib import Path

import pandas as pd

from ..envs.config import MIXED_FAMILIES, EnvConfig
from ..hazards.families import FAMILIES, SPLITS, split_seeds
from .episode import run_episode
from .policy import available_policies, make_policy

__all__ = ["EvalConfig", "scenario_list", "evaluate", "save_results", "TIMING_COLUMNS", "KEY_COLUMNS",
           "METRIC_COLUMNS", "deterministic_columns"]

#: identifying columns of each row, in order
KEY_COLUMNS = ("method", "feeder", "n_crews", "family", "seed", "scenario", "fingerprint")
#: metric columns from :func:`run_episode`, in order
METRIC_COLUMNS = ("ens_mwh", "crit_t95_min", "travel_km", "idle_h", "decisions", "events", "replans", "violations",
                  "reroutes", "switch_ops", "repairs", "hours", "runtime_ms_per_decision",
                  "runtime_ms_per_replan", "terminated", "truncated")
#: wall-clock columns: the only ones that differ between two runs of the same configuration
TIMING_COLUMNS = ("runtime_ms_per_decision", "runtime_ms_per_replan")

#: modules that register extra policies when imported (absent ones are skipped)
_POLICY_MODULES = ("marl_restore.eval.heuristics",)


def _load_policy_modules(extra: tuple[str, ...] = ()) -> None:
    for mod in (*_POLICY_MODULES, *extra):
        if mod != "__main__" and mod not in sys.modules and importlib.util.find_spec(mod) is not None:
            importlib.import_module(mod)


def _defining_modules(methods) -> tuple[str, ...]:
    """Modules that define the given policies, so spawned workers can import (and register) them."""
    from .policy import policy_module

    return tuple(sorted({policy_module(m) for m in methods} - {""}))


def deterministic_columns(df: pd.DataFrame) -> list[str]:
    """The columns of ``df`` that are reproducible (everything but :data:`TIMING_COLUMNS`)."""
    return [c for c in df.columns if c not in TIMING_COLUMNS]


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation run.

    Attributes:
        feeder: built-in feeder name (``ieee13``, ``ieee123``) or a feeder folder.
        n_crews: number of crews K.
        methods: policy names (see :func:`marl_restore.eval.policy.available_policies`).
        family: a scenario family, or ``"mixed"`` (hurricane, flood, combined, shifted in equal shares).
        n_scenarios: number of scenarios: the first ``n_scenarios`` seeds of ``split`` after ``seed_offset``.
        split: seed split ("train", "validation", "test").
        workers: worker processes (1 runs in-process).
        horizon_h: episode horizon in hours.
        seed_offset: index of the first seed within the split.
        record_dir: when set, one replay file per episode is written there (needs
            :mod:`marl_restore.replay.recorder`; skipped when that module is absent).
    """

    feeder: str = "ieee13"
    n_crews: int = 3
    methods: tuple[str, ...] = ("random", "hold")
    family: str = "mixed"
    n_scenarios: int = 300
    split: str = "test"
    workers: int = 2
    horizon_h: float = 168.0
    seed_offset: int = 0
    record_dir: str | None = None

    def __post_init__(self):
        if isinstance(self.methods, str):
            object.__setattr__(self, "methods", (self.methods,))
        elif isinstance(self.methods, list):
            object.__setattr__(self, "methods", tuple(self.methods))
        if isinstance(self.record_dir, Path):
            object.__setattr__(self, "record_dir", str(self.record_dir))

    def validate(self) -> "EvalConfig":
        """Check every field; raise ``ValueError`` naming the first bad one."""
        from ..grid.feeder import builtin_feeders

        def _is_int(v):
            return isinstance(v, int) and not isinstance(v, bool)

        if not isinstance(self.feeder, str) or not (self.feeder in builtin_feeders() or Path(self.feeder).is_dir()):
            raise ValueError(f"EvalConfig.feeder = {self.feeder!r}: choose one of {', '.join(builtin_feeders())} "
                             f"or an existing feeder folder")
        if not _is_int(self.n_crews) or self.n_crews < 1:
            raise ValueError(f"EvalConfig.n_crews = {self.n_crews!r}: must be an integer >= 1")
        if not isinstance(self.methods, tuple) or not self.methods:
            raise ValueError(f"EvalConfig.methods = {self.methods!r}: give at least one method; "
                             f"available: {', '.join(available_policies())}")
        _load_policy_modules()
        for m in self.methods:
            if m not in available_policies():
                raise ValueError(f"EvalConfig.methods: unknown method {m!r}; available: "
                                 f"{', '.join(available_policies())}")
        if len(set(self.methods)) != len(self.methods):
            raise ValueError(f"EvalConfig.methods = {self.methods!r}: a method is listed twice")
        if self.family != "mixed" and self.family not in FAMILIES:
            raise ValueError(f"EvalConfig.family = {self.family!r}: choose 'mixed' or one of {', '.join(FAMILIES)}")
        if self.split not in SPLITS:
            raise ValueError(f"EvalConfig.split = {self.split!r}: choose one of {', '.join(SPLITS)}")
        if not _is_int(self.n_scenarios) or self.n_scenarios < 1:
            raise ValueError(f"EvalConfig.n_scenarios = {self.n_scenarios!r}: must be an integer >= 1")
        if not _is_int(self.seed_offset) or self.seed_offset < 0:
            raise ValueError(f"EvalConfig.seed_offset = {self.seed_offset!r}: must be an integer >= 0")
        lo, hi = SPLITS[self.split]
        if self.seed_offset + self.n_scenarios > hi - lo:
            raise ValueError(f"EvalConfig.n_scenarios = {self.n_scenarios}: split {self.split!r} holds {hi - lo} "
                             f"seeds, asked for {self.n_scenarios} from offset {self.seed_offset}")
        if not _is_int(self.workers) or self.workers < 1:
            raise ValueError(f"EvalConfig.workers = {self.workers!r}: must be an integer >= 1")
        if (not isinstance(self.horizon_h, (int, float)) or isinstance(self.horizon_h, bool)
                or not math.isfinite(self.horizon_h) or self.horizon_h <= 0):
            raise ValueError(f"EvalConfig.horizon_h = {self.horizon_h!r}: must be a number > 0")
        if self.record_dir is not None and not isinstance(self.record_dir, str):
            raise ValueError(f"EvalConfig.record_dir = {self.record_dir!r}: must be a folder path or None")
        self.env_config().validate()
        return self

    def env_config(self) -> EnvConfig:
        base = EnvConfig()
        return EnvConfig(feeder=self.feeder, n_crews=self.n_crews, family=self.family, split=self.split,
                         sim=replace(base.sim, horizon_h=float(self.horizon_h)))


def scenario_list(cfg: EvalConfig) -> list[tuple[int, str]]:
    """The ``(seed, family)`` pairs of an evaluation, in order.

    The first ``n_scenarios`` seeds of the split (after ``seed_offset``); with ``family="mixed"``
    the ``i``-th seed gets ``MIXED_FAMILIES[i % 4]``, so the families come in equal shares
    (75 each of the 300 test scenarios).
    """
    seeds = split_seeds(cfg.split, cfg.n_scenarios, start=cfg.seed_offset)
    if cfg.family == "mixed":
        return [(int(s), MIXED_FAMILIES[i % len(MIXED_FAMILIES)]) for i, s in enumerate(seeds)]
    return [(int(s), cfg.family) for s in seeds]


# ---------------------------------------------------------------------------------------------- worker
_ENV_CACHE: dict = {}


def _get_env(env_cfg: EnvConfig):
    key = (env_cfg.feeder, env_cfg.n_crews, env_cfg.sim.horizon_h)
    e = _ENV_CACHE.get(key)
    if e is None:
        from ..envs.restore_env import env as make_env
        e = _ENV_CACHE[key] = make_env(config=env_cfg)
    return e


def _build_policy(method: str, seed: int):
    """A fresh policy; seeded from the scenario seed when its constructor takes ``seed``."""
    try:
        return make_policy(method, seed=int(seed))
    except TypeError:
        return make_policy(method)


def _run_task(env_cfg: EnvConfig, method: str, index: int, seed: int, family: str,
              record_dir: str | None) -> dict:
    e = _get_env(env_cfg)
    policy = _build_policy(method, seed)
    options = {"scenario_seed": int(seed), "family": family}
    run_env = e
    if record_dir:
        from ..replay.recorder import RecordingEnv

        target = Path(record_dir) / f"{method}__{e.unwrapped.feeder.name}_K{env_cfg.n_crews}__{family}_{seed}.jsonl"
        run_env = RecordingEnv(e, target, label=method)
        run_env.set_explainer(policy)
    metrics = run_episode(run_env, policy, options=options, seed=int(seed))
    u = e.unwrapped
    row = {"method": method, "feeder": u.feeder.name, "n_crews": env_cfg.n_crews, "family": family,
           "seed": int(seed), "scenario": int(index), "fingerprint": u.scenario.fingerprint()}
    row.update(metrics)
    return row


def _run_chunk(env_cfg: EnvConfig, tasks: list, record_dir: str | None,
               modules: tuple[str, ...] = ()) -> list[dict]:
    _load_policy_modules(modules)
    if "torch" in sys.modules:  # small graphs: extra intra-op threads only oversubscribe the cores
        sys.modules["torch"].set_num_threads(1)
    return [_run_task(env_cfg, m, i, s, f, record_dir) for (m, i, s, f) in tasks]


def _chunks(tasks: list, workers: int) -> list[list]:
    # a few chunks per worker: balances load while keeping per-submit overhead small
    size = max(1, min(25, math.ceil(len(tasks) / (4 * workers))))
    return [tasks[i:i + size] for i in range(0, len(tasks), size)]


def _progress():
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), transient=False)


def evaluate(cfg: EvalConfig, progress: bool = True) -> pd.DataFrame:
    """Run every method of ``cfg`` on every scenario of :func:`scenario_list`; one row per pair.

    Columns: :data:`KEY_COLUMNS` then :data:`METRIC_COLUMNS`. Rows are sorted by method (in
    ``cfg.methods`` order) then scenario order.
    """
    cfg.validate()
    env_cfg = cfg.env_config()
    scenarios = scenario_list(cfg)
    tasks = [(m, i, s, f) for m in cfg.methods for i, (s, f) in enumerate(scenarios)]
    if cfg.record_dir:
        Path(cfg.record_dir).mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    workers = min(cfg.workers, len(tasks))
    bar = _progress() if progress else None
    try:
        if bar is not None:
            bar.start()
            tid = bar.add_task(f"{cfg.feeder} K={cfg.n_crews} {cfg.family}", total=len(tasks))
        if workers <= 1:
            for t in tasks:
                rows.extend(_run_chunk(env_cfg, [t], cfg.record_dir))
                if bar is not None:
                    bar.advance(tid)
        else:
            modules = _defining_modules(cfg.methods)
            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futs = {pool.submit(_run_chunk, env_cfg, chunk, cfg.record_dir, modules): len(chunk)
                        for chunk in _chunks(tasks, workers)}
                for fut in as_completed(futs):
                    rows.extend(fut.result())
                    if bar is not None:
                        bar.advance(tid, futs[fut])
    finally:
        if bar is not None:
            bar.stop()
    order = {m: k for k, m in enumerate(cfg.methods)}
    rows.sort(key=lambda r: (order[r["method"]], r["scenario"]))
    df = pd.DataFrame(rows)
    cols = list(KEY_COLUMNS) + [c for c in METRIC_COLUMNS if c in df.columns]
    cols += [c for c in df.columns if c not in cols]
    df = df[cols].reset_index(drop=True)
    _check_same_scenarios(df)
    return df


def _check_same_scenarios(df: pd.DataFrame) -> None:
    ref = None
    for m, g in df.groupby("method", sort=False):
        key = list(zip(g["seed"], g["family"], g["fingerprint"]))
        if ref is None:
            ref = key
        elif key != ref:
            raise RuntimeError(f"method {m!r} saw different scenarios from the first method")


# ---------------------------------------------------------------------------------------------- output
def save_results(df: pd.DataFrame, cfg: EvalConfig, out_dir: str | Path) -> dict[str, Path]:
    """Write ``results.csv``, ``run.json``, the summary tables (text and markdown) and box plots."""
    import marl_restore

    from . import report, stats

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}

    paths["results"] = out / "results.csv"
    df.to_csv(paths["results"], index=False)

    run = {
        "marl_restore_version": marl_restore.__version__,
        "config": asdict(cfg),
        "scenarios": [{"seed": s, "family": f} for s, f in scenario_list(cfg)],
        "argv": list(sys.argv),
        "python": sys.version.split()[0],
        "timestamp": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "n_rows": int(len(df)),
    }
    paths["run"] = out / "run.json"
    paths["run"].write_text(json.dumps(run, indent=2) + "\n", encoding="utf-8")

    tables = {
        "summary": ("Median [25th-75th pct]", stats.summary_table(df)),
        "by_family": ("Per family: median [25th-75th pct]", stats.per_family_table(df)),
        "by_feeder": ("Per feeder: median [25th-75th pct]", stats.per_feeder_table(df)),
    }
    text_parts, md_parts = [], []
    for name, (title, tab) in tables.items():
        t, md = report.format_table(tab, title=title)
        text_parts.append(report.render_text(t))
        md_parts.append(f"## {title}\n\n{md}\n")
        paths[f"{name}_md"] = out / f"{name}.md"
        paths[f"{name}_md"].write_text(md + "\n", encoding="utf-8")
    iqm = stats.iqm_table(df, metric="ens_mwh")
    paths["iqm_csv"] = out / "iqm_ens.csv"
    iqm.to_csv(paths["iqm_csv"])
    t, md = report.format_frame(iqm.drop(columns=["iqm", "ci_lo", "ci_hi"]), title="ENS (MWh): IQM [95% bootstrap CI]")
    text_parts.append(report.render_text(t))
    md_parts.append(f"## ENS (MWh): IQM [95% bootstrap CI]\n\n{md}\n")
    paths["iqm_md"] = out / "iqm_ens.md"
    paths["iqm_md"].write_text(md + "\n", encoding="utf-8")
    if df["method"].nunique() > 1:
        pc = stats.paired_comparison(df, metric="ens_mwh")
        paths["paired_csv"] = out / "paired_ens.csv"
        pc.to_csv(paths["paired_csv"], index=False)
        t, md = report.format_frame(stats.format_paired(pc), title="Paired comparison, ENS (MWh)")
        text_parts.append(report.render_text(t))
        md_parts.append(f"## Paired comparison, ENS (MWh)\n\n{md}\n")
    paths["tables_txt"] = out / "tables.txt"
    paths["tables_txt"].write_text("\n".join(text_parts), encoding="utf-8")
    paths["tables_md"] = out / "tables.md"
    paths["tables_md"].write_text("\n".join(md_parts), encoding="utf-8")

    paths["box_plots"] = report.box_plots(df, out / "box_plots.png")
    return paths
