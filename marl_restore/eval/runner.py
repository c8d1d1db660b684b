"""Batch evaluation: every method on the same list of test scenarios, in parallel worker processes
(``backend="local"``) or Ray tasks (``backend="ray"``: the same chunks, on :class:`~marl_restore.workers.RayPool`).

:func:`evaluate` runs each (method, scenario) pair once and returns one row per pair. Every method
sees exactly the same ``(seed, family)`` list (checked through each scenario's fingerprint column),
and rows are sorted by method order then scenario order, so a configuration gives the same frame
whatever the worker count or backend (up to the wall-clock policy timing columns, :data:`TIMING_COLUMNS`).
A chunk that fails is retried once, an episode per task; what fails again is reported by method and
seed (:class:`TaskError`) after the rest have run.
Writing the results is :mod:`.results`'s job.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict
from pathlib import Path

import pandas as pd
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from .._atomic import atomic_open, inside, safe_name
from ..envs.config import EnvConfig
from ..grid.loader import load_feeder
from ..envs.restore_env import env as make_env
from ..policies import METRICS, TIMING_METRICS, EpisodeJob, make_policy, policy_class, policy_module, run_episodes
from ..replay.recorder import RecordingEnv
from ..workers import RayPool, TaskFailure, WorkerPool, set_torch_threads
from .config import EvalConfig, scenario_list

__all__ = ["evaluate", "add_bound_rows", "BOUND_METHOD", "PartialResults", "TaskError", "TIMING_COLUMNS", "KEY_COLUMNS",
           "METRIC_COLUMNS", "deterministic_columns"]

#: identifying columns of each row, in order
KEY_COLUMNS = ("method", "feeder", "n_crews", "family", "seed", "scenario", "fingerprint")
#: metric columns from :func:`~marl_restore.policies.run_episode`, in order
METRIC_COLUMNS = tuple(m.name for m in METRICS)
#: wall-clock columns: the only ones that differ between two runs of the same configuration
TIMING_COLUMNS = TIMING_METRICS
#: wall-clock columns a policy adds to its own rows (the MILP's solve times, and the caps they hit)
POLICY_TIMING_COLUMNS = ("milp_solve_ms_mean", "milp_solve_ms_max", "milp_cap_hits")


def deterministic_columns(df: pd.DataFrame) -> list[str]:
    """The columns of ``df`` that are reproducible (everything but :data:`TIMING_COLUMNS`)."""
    return [c for c in df.columns if c not in TIMING_COLUMNS and c not in POLICY_TIMING_COLUMNS]


# ---------------------------------------------------------------------------------------------- worker
_ENV_CACHE: dict[tuple, object] = {}


def _get_env(env_cfg: EnvConfig, slot: int = 0):
    """The worker's env of this configuration for lockstep slot ``slot`` (kept between chunks)."""
    e = _ENV_CACHE.get((env_cfg, slot))
    if e is None:
        e = _ENV_CACHE[(env_cfg, slot)] = make_env(config=env_cfg)
    return e


def _run_chunk(cfg: EvalConfig, env_cfg: EnvConfig, tasks: list) -> list[dict]:
    """The rows of ``tasks`` (in order), ``cfg.batch_envs`` episodes at a time in lockstep."""
    jobs = []
    for m, i, s, f in tasks:
        policy = make_policy(m, **cfg.options_for(m))
        jobs.append(EpisodeJob((m, f, s), policy, options={"scenario_seed": int(s), "family": f}, seed=int(s)))
    set_torch_threads(cfg.torch_threads)  # a learned policy may have loaded torch just now
    played: dict[int, object] = {}

    def env_for(job: EpisodeJob, slot: int):
        e = played[id(job)] = _get_env(env_cfg, slot)
        if not cfg.record_dir:
            return e
        m, f, s = job.env
        name = f"{safe_name(m)}__{safe_name(e.unwrapped.feeder.name)}_K{env_cfg.n_crews}__{safe_name(f)}_{s}"
        rec = RecordingEnv(e, inside(cfg.record_dir, name + ".jsonl"), label=m)
        rec.set_explainer(job.policy)
        return rec

    rows: list = [None] * len(tasks)
    for j, metrics in run_episodes(jobs, n_envs=cfg.batch_envs, env_for=env_for):
        m, i, s, f = tasks[j]
        u = played.pop(id(jobs[j])).unwrapped  # its env still holds the episode: the next starts after this
        rows[j] = {"method": m, "feeder": u.feeder.name, "n_crews": env_cfg.n_crews, "family": f, "seed": int(s),
                   "scenario": int(i), "fingerprint": u.scenario.fingerprint()}
        rows[j].update(metrics)
        policy = jobs[j].policy
        if getattr(policy, "uses_hindsight", False) and getattr(policy, "result", None) is not None:
            rows[j]["bound_mwh"] = float(policy.result.bound_mwh)
            rows[j]["hindsight_schedule"] = str(policy.chosen)
    return rows


def _chunks(tasks: list, workers: int, batch_envs: int, batched: set[str]) -> list[list]:
    """Tasks in chunks of one method each: serially one task per chunk (rows stream as each ends), in
    parallel a few chunks per worker (balances load while keeping per-submit overhead small). A
    method in ``batched`` (a :class:`~marl_restore.policies.BatchPolicy`) gets up to four times
    ``batch_envs`` tasks per chunk: they run ``batch_envs`` at a time in lockstep, and a finished
    episode's place is taken by the next of its chunk, so the batch stays full until the chunk's end.
    It gets no more than its share of the workers (``ceil(n / workers)``), so that a method with few
    episodes still runs on every worker."""
    out = []
    for m in dict.fromkeys(t[0] for t in tasks):
        mine = [t for t in tasks if t[0] == m]
        size = 1 if workers <= 1 else max(1, min(25, math.ceil(len(tasks) / (4 * workers))))
        if m in batched and batch_envs > 1:
            size = max(size, min(4 * batch_envs, math.ceil(len(mine) / max(workers, 1))))
        out += [mine[i:i + size] for i in range(0, len(mine), size)]
    return out


class TaskError(RuntimeError):
    """Episodes that failed twice (they were retried once): the message names each one's method and seed."""


def _pool(cfg: EvalConfig, workers: int, modules: tuple[str, ...]):
    """The worker pool of ``cfg.backend``."""
    if cfg.backend == "ray":
        return RayPool(num_cpus=cfg.workers, address=cfg.address, modules=modules, torch_threads=cfg.torch_threads)
    return WorkerPool(workers if workers > 1 else 0, modules=modules, torch_threads=cfg.torch_threads)


def _play(pool, cfg: EvalConfig, env_cfg: EnvConfig, chunks: list[list], played) -> None:
    """Run ``chunks``, calling ``played(rows, n_tasks)`` as each ends. A chunk that fails (raises, or
    its worker dies) is retried once, one episode per task, so the retry pins down the episode at
    fault and the others of its chunk still count; what fails again raises :class:`TaskError`."""
    failed: list = []
    for j, res in pool.unordered(_run_chunk, [(cfg, env_cfg, c) for c in chunks], failures=True):
        if isinstance(res, TaskFailure):
            failed.append(chunks[j])
        else:
            played(res, len(chunks[j]))
    if not failed:
        return
    retry = [[t] for c in failed for t in c]
    bad = []
    for j, res in pool.unordered(_run_chunk, [(cfg, env_cfg, c) for c in retry], failures=True):
        if isinstance(res, TaskFailure):
            m, i, s, f = retry[j][0]
            bad.append(f"method {m!r} on seed {s} ({f}, scenario {i}): {res.error}")
        else:
            played(res, 1)
    if bad:
        raise TaskError(f"{len(bad)} episode(s) failed twice (retried once): " + "; ".join(sorted(bad)))


def _progress() -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), transient=False)


def _config_key(cfg: EvalConfig) -> dict:
    """What must match for finished rows of an earlier run to count as this run's (not workers or output paths)."""
    d = asdict(cfg)
    for k in ("workers", "record_dir", "torch_threads", "batch_envs", "backend", "address"):
        d.pop(k)
    d["methods"] = sorted(d["methods"])
    return json.loads(json.dumps(d, sort_keys=True, default=str))


class PartialResults:
    """Finished rows streamed to a JSON-lines file as they arrive, so an interrupted run loses nothing.

    Line 1 holds the configuration; ``resume`` reads the rows of an earlier run of the same
    configuration back (a file of another configuration is refused).
    """

    def __init__(self, path: str | Path, cfg: EvalConfig, resume: bool):
        self.path = Path(path)
        self.rows: list[dict] = []
        key = _config_key(cfg)
        if resume and self.path.is_file():
            lines = self.path.read_text(encoding="utf-8").splitlines()
            try:
                head = json.loads(lines[0]) if lines else {}
                rows = []
                for line in lines[1:]:
                    try:
                        rows.append(json.loads(line))
                    except json.JSONDecodeError:  # the line being written when the run died
                        break
            except json.JSONDecodeError:
                head, rows = {}, []
            if head.get("config") != key:
                raise ValueError(f"{self.path}: these partial results are of another configuration; run without "
                                 "--resume (they will be replaced) or with the configuration they were made with")
            self.rows = rows
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(self.path, "w", encoding="utf-8") as fh:  # rewrite: drops a torn last line
            fh.write(json.dumps({"config": key}) + "\n")
            for r in self.rows:
                fh.write(json.dumps(r) + "\n")
        self._fh = open(self.path, "a", encoding="utf-8")

    def done(self) -> set[tuple[str, int]]:
        return {(r["method"], int(r["scenario"])) for r in self.rows}

    def add(self, rows: list[dict]) -> None:
        for r in rows:
            self._fh.write(json.dumps(r) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows.extend(rows)

    def close(self, remove: bool) -> None:
        self._fh.close()
        if remove:
            self.path.unlink(missing_ok=True)


def evaluate(cfg: EvalConfig, progress: bool = True, partial: str | Path | None = None,
             resume: bool = False, title: str | None = None) -> pd.DataFrame:
    """Run every method of ``cfg`` on every scenario of :func:`scenario_list`; one row per pair.

    Columns: :data:`KEY_COLUMNS` then :data:`METRIC_COLUMNS`. Rows are sorted by method (in
    ``cfg.methods`` order) then scenario order.

    Args:
        partial: stream finished rows to this JSON-lines file (removed when the run completes).
        resume: with ``partial``, skip the (method, scenario) pairs an interrupted run of the
            same configuration finished.
        title: the progress bar's label (default: feeder, K and family).
    """
    cfg.validate()
    load_feeder(cfg.feeder)  # a malformed feeder fails here, whole, not inside a worker
    env_cfg = cfg.env_config()
    scenarios = scenario_list(cfg)
    store = PartialResults(partial, cfg, resume) if partial is not None else None
    finished = store.done() if store is not None else set()
    rows: list[dict] = list(store.rows) if store is not None else []
    tasks = [(m, i, s, f) for m in cfg.methods for i, (s, f) in enumerate(scenarios) if (m, i) not in finished]
    if cfg.record_dir:
        Path(cfg.record_dir).mkdir(parents=True, exist_ok=True)
    workers = min(cfg.workers, max(len(tasks), 1))
    batched = {m for m in cfg.methods if callable(getattr(policy_class(m), "act_batch", None))}
    modules = tuple(sorted({policy_module(m) for m in cfg.methods} - {""}))
    bar = _progress() if progress else None
    complete = False
    try:
        with _pool(cfg, workers, modules) as pool:
            slots = pool.slots if cfg.backend == "ray" and tasks else workers  # Ray: the cluster's CPUs
            chunks = _chunks(tasks, slots, cfg.batch_envs, batched)
            if bar is not None:
                bar.start()
                tid = bar.add_task(title or f"{cfg.feeder} K={cfg.n_crews} {cfg.family}", total=len(scenarios) * len(cfg.methods),
                                   completed=len(rows))

            def played(chunk_rows: list, n: int) -> None:
                rows.extend(chunk_rows)
                if store is not None:
                    store.add(chunk_rows)
                if bar is not None:
                    bar.advance(tid, n)

            _play(pool, cfg, env_cfg, chunks, played)
        complete = True
    finally:
        if bar is not None:
            bar.stop()
        if store is not None:
            store.close(remove=complete)
    order = {m: k for k, m in enumerate(cfg.methods)}
    rows.sort(key=lambda r: (order[r["method"]], r["scenario"]))
    df = pd.DataFrame(rows)
    cols = list(KEY_COLUMNS) + [c for c in METRIC_COLUMNS if c in df.columns]
    cols += [c for c in df.columns if c not in cols]
    df = df[cols].reset_index(drop=True)
    _check_same_scenarios(df)
    return add_bound_rows(df)


#: the method name of the hindsight bound's rows
BOUND_METHOD = "hindsight-bound"


def add_bound_rows(df: pd.DataFrame) -> pd.DataFrame:
    """With ``hindsight`` among the methods: a ``hindsight-bound`` row per scenario (its ENS is the
    bound, the other metrics empty) after the hindsight rows, and ``gap_to_bound_mwh`` (ENS minus
    the scenario's bound) on every row."""
    if "bound_mwh" not in df.columns or not df["bound_mwh"].notna().any():
        return df
    hs = df[df["bound_mwh"].notna()]
    hs = hs[hs["method"] == hs["method"].iloc[0]]  # one set of bound rows (hindsight and hindsight-milp share it)
    bound = dict(zip(hs["scenario"], hs["bound_mwh"]))
    rows = hs[list(KEY_COLUMNS)].copy()
    rows["method"] = BOUND_METHOD
    rows["ens_mwh"] = hs["bound_mwh"].to_numpy()
    out = pd.concat([df, rows], ignore_index=True)
    order = list(dict.fromkeys(df["method"]))
    order.insert(order.index(hs["method"].iloc[0]) + 1, BOUND_METHOD)
    rank = {m: k for k, m in enumerate(order)}
    out = out.sort_values(["method", "scenario"], key=lambda col: col.map(rank) if col.name == "method" else col,
                          kind="stable").reset_index(drop=True)
    out["gap_to_bound_mwh"] = out["ens_mwh"] - out["scenario"].map(bound)
    out = out.drop(columns=["bound_mwh"])
    return out


def _check_same_scenarios(df: pd.DataFrame) -> None:
    ref = None
    for m, g in df.groupby("method", sort=False):
        key = list(zip(g["seed"], g["family"], g["fingerprint"]))
        if ref is None:
            ref = key
        elif key != ref:
            raise RuntimeError(f"method {m!r} saw different scenarios from the first method")
