"""The ``marl-restore`` command line.

Subcommands import their modules (and through them numpy, torch, pandas, ...) when they run, so
``marl-restore --help`` stays fast: that is the reason for every function-local import here.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .workers import (BACKENDS, BackendUnavailable, check_backend, import_ray, install_sigterm_as_interrupt,
                      set_torch_threads)

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Post-storm distribution restoration with multi-agent RL.")
console = Console(width=None if sys.stdout.isatty() else 150)
err_console = Console(stderr=True, soft_wrap=True)


def fail(message: str, code: int = 2) -> None:
    err_console.print(f"[bold red]error:[/] {escape(message)}")  # a message's brackets are text, not markup
    raise typer.Exit(code)


def _names(text: str) -> tuple[str, ...]:
    """The names of a comma-separated option, stripped, empty ones dropped."""
    return tuple(m.strip() for m in text.split(",") if m.strip())


def _writable_file(path: Path, option: str) -> Path:
    """Check, before any work, that ``path`` can be written (its folder exists or can be made)."""
    if path.is_dir():
        fail(f"{option} {path}: is a folder; give a file name")
    _writable_dir(path.parent, option, shown=path)
    return path


def _writable_dir(folder: Path, option: str, shown: Path | None = None) -> Path:
    """Check, before any work, that files can be written in ``folder`` (made if missing)."""
    shown = folder if shown is None else shown
    probe = folder
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        fail(f"{option} {shown}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        fail(f"{option} {shown}: {probe} is not writable")
    return folder


def _backend(backend: str, address: str | None) -> None:
    """Check --backend and --address before any work; with ray, that Ray is installed."""
    try:
        check_backend(backend, address, "--backend", "--address")
        if backend == "ray":
            import_ray()
    except (ValueError, BackendUnavailable) as exc:
        fail(str(exc))


def _feeder(name: str):
    from .grid import FeederFormatError, load_feeder

    try:
        return load_feeder(name)
    except (FileNotFoundError, FeederFormatError) as exc:
        fail(str(exc))


@app.command("generate-feeder")
def generate_feeder_cmd(
    out: Path = typer.Option(..., help="folder to write the feeder to"),
    seed: int = typer.Option(0, min=0, help="the feeder's seed (the same seed writes the same files)"),
    trunk_km: Optional[float] = typer.Option(None, help="trunk length (default: drawn, 3-8 km)"),
    laterals: Optional[int] = typer.Option(None, help="number of laterals (default: drawn, 4-12)"),
    ties: Optional[int] = typer.Option(None, help="normally open ties (default: drawn, 1-2)"),
    switch_spacing_km: Optional[float] = typer.Option(
        None, help="about one trunk sectionalizing switch per this many km (default 2; smaller: more switches)"),
    regulators: bool = typer.Option(False, help="place trunk voltage regulators where the intact feeder needs them "
                                                "(long or heavily loaded trunks)"),
) -> None:
    """Write a procedural radial feeder (trunk, laterals, protection, ties) as a feeder folder."""
    from .grid import load_feeder
    from .grid.generate import generate_feeder

    _writable_dir(out, "--out")
    try:
        folder = generate_feeder(out, seed, trunk_km=trunk_km, n_laterals=laterals, n_ties=ties,
                                 switch_spacing_km=switch_spacing_km, regulators=regulators)
        f = load_feeder(folder)
    except ValueError as exc:
        fail(str(exc))
    console.print(f"{f.name}: {f.n_buses} buses, {f.components.n} components, {f.topology.n_sections} sections, "
                  f"{len(f.topology.switch_comp)} switches, {f.topology.load_kw.sum():.0f} kW; written to {folder}")


@app.command("plot-training")
def plot_training_cmd(
    runs: list[Path] = typer.Argument(..., help="training run folders (each with tb/)"),
    out: Path = typer.Option(..., help="PNG to write"),
    label: list[str] = typer.Option([], help="a legend label per run, in order (default: the folder names)"),
    reference: list[str] = typer.Option([], help="a dashed level, LABEL=VALUE (e.g. a teacher's validation ENS); repeatable"),
    title: str = typer.Option("", help="figure title"),
) -> None:
    """Plot validation ENS against updates and wall time from runs' TensorBoard scalars."""
    from .train.curves import learning_curve, plot_learning_curves  # lazy: tensorboard and matplotlib

    if label and len(label) != len(runs):
        fail(f"--label: {len(label)} label(s) for {len(runs)} run(s); give one per run or none")
    refs = {}
    for r in reference:
        name, sep, value = r.rpartition("=")
        try:
            refs[name] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name:
            fail(f"--reference {r!r}: expected LABEL=VALUE, e.g. greedy-value=98.4")
    labels = label or [p.name for p in runs]
    try:
        png = plot_learning_curves(dict(zip(labels, runs)), out, refs, title)
        for lab, run in zip(labels, runs):
            rows = learning_curve(run)
            best = min(rows, key=lambda r: r["value"])
            console.print(f"{lab}: {len(rows)} evaluations, first {rows[0]['value']:.2f} MWh (update {rows[0]['update']}), "
                          f"best {best['value']:.2f} MWh (update {best['update']}, {best['minutes']:.1f} min)")
    except (FileNotFoundError, ValueError) as exc:
        fail(str(exc))
    console.print(f"written {png}")


@app.command("import-dss")
def import_dss_cmd(
    master: Path = typer.Argument(..., help="the OpenDSS master file (e.g. Master.dss)"),
    out: Path = typer.Option(..., help="feeder folder to write (must not exist unless --overwrite)"),
    redirect: list[Path] = typer.Option([], help="a file compiled after the master (repeatable), e.g. Fuses.DSS"),
    buscoords: Optional[Path] = typer.Option(None, help="bus coordinates file read after the master"),
    keep_secondaries: bool = typer.Option(False, help="keep service transformers and secondary (triplex) networks"),
    layout: str = typer.Option("error", help="error | tree: what to do when the circuit has no bus coordinates"),
    sidecar: Optional[Path] = typer.Option(None, help="folder with settings.csv, critical_loads.csv, depots.csv, "
                                                       "protection.csv to merge into the imported feeder"),
    overwrite: bool = typer.Option(False, help="replace --out if it exists"),
) -> None:
    """Import an OpenDSS circuit into a feeder folder (docs/feeder_format.md) that you can then edit."""
    from .grid import FeederFormatError, load_feeder
    from .grid.opendss import DssSource, write_feeder_folder

    try:
        src = DssSource(master, tuple(redirect), buscoords, keep_secondaries, layout, sidecar=sidecar).validate()
        folder = write_feeder_folder(src, out, overwrite=overwrite)
        s = load_feeder(folder).summary()
    except (FileNotFoundError, FileExistsError, FeederFormatError, ValueError) as exc:
        fail(str(exc))
    console.print(f"[bold]{s['name']}[/]: {s['buses']} buses, {s['branches']} branches, {s['loads']} loads "
                  f"({s['total_load_kw']:.0f} kW), {s['components']} components, {s['switches']} switches; "
                  f"written to {folder} (notes in {folder / 'IMPORT.md'})")


@app.command()
def feeders() -> None:
    """List the built-in feeders with their sizes."""
    from .grid import builtin_feeders, load_feeder

    t = Table(title="Built-in feeders")
    cols = ("name", "buses", "branches", "loads", "total_load_kw", "customers", "critical_loads", "components",
            "switches", "depots", "road_nodes", "road_segments")
    for c in cols:
        t.add_column(c, justify="left" if c == "name" else "right")
    for name in builtin_feeders():
        s = load_feeder(name).summary()
        t.add_row(*(str(s[c]) for c in cols))
    console.print(t)


@app.command()
def scenario(
    feeder: str = typer.Option("ieee123", help="built-in feeder name, a feeder folder or an OpenDSS .dss file"),
    family: str = typer.Option("hurricane", help="hurricane | flood | combined | shifted"),
    seed: int = typer.Option(0, min=0, help="scenario seed (see the seed splits in the README)"),
    plot: Optional[Path] = typer.Option(None, help="write a map of the scenario to this PNG file"),
) -> None:
    """Sample one scenario and print its summary: damage by class, tickets per hour, roads, critical loads."""
    import numpy as np  # lazy: numpy: keeps --help fast

    from .grid import CLASS_NAMES, energized
    from .hazards import FAMILIES, sample_scenario

    if family not in FAMILIES:
        fail(f"unknown family {family!r}; choose one of {', '.join(FAMILIES)}")
    if plot is not None:
        _writable_file(plot, "--plot")
    fd = _feeder(feeder)
    sc = sample_scenario(fd, family, seed)
    hz = sc.hazard
    head = f"[bold]{fd.name}[/] · {family} · seed {seed} · fingerprint {sc.fingerprint()}"
    console.print(head)
    if hz.track is not None:
        console.print(f"  hurricane Cat {hz.category}: dp {hz.dp_hpa:.0f} hPa, R_m {hz.rm_km:.0f} km, B {hz.b:.2f}, "
                      f"heading {hz.track.heading_deg:.0f} deg, {hz.track.speed_mps:.1f} m/s; "
                      f"peak gust on assets {sc.gust_mps.max():.1f} m/s")
    if hz.flood is not None:
        console.print(f"  flood: channel peak {hz.flood.peak_depth_m:.2f} m, GP sigma {hz.flood_sigma_m:.2f} m, "
                      f"l {hz.flood_ell_km:.1f} km; max depth on assets {sc.depth_m.max():.2f} m")
    console.print(f"  copula l {hz.copula_ell_km:.2f} km; rho_0 {sc.rho.rho0:.2f}; local clock at t=0 {sc.clock_h0:.1f} h")

    comps = fd.components
    t = Table(title="Damage by class")
    t.add_column("class", no_wrap=True)
    for c in ("n", "damaged", "known@0", "mean p", "est. repair h"):
        t.add_column(c, justify="right", no_wrap=True)
    known0 = np.zeros(comps.n, bool)
    known0[sc.initial_known] = True
    for k, name in enumerate(CLASS_NAMES):
        sel = comps.cls == k
        if not sel.any():
            continue
        t.add_row(name, str(int(sel.sum())), str(int((sc.damaged & sel).sum())), str(int((known0 & sel).sum())),
                  f"{sc.p_damage[sel].mean():.3f}", f"{sc.repair_estimate_h[k]:.1f}")
    t.add_row("total", str(comps.n), str(sc.n_damaged), str(int(known0.sum())), f"{sc.p_damage.mean():.3f}", "")
    console.print(t)

    times = np.array([tt for tt, _ in sc.tickets()])
    tk = Table(title="Tickets confirmed per 6 h (after t=0)")
    edges = np.arange(0, 54, 6)
    counts = np.histogram(times, bins=np.r_[edges, np.inf])[0] if len(times) else np.zeros(len(edges), int)
    for lo in edges[:-1]:
        tk.add_column(f"{lo:.0f}-{lo + 6:.0f}h", justify="right")
    tk.add_column(">48h", justify="right")
    tk.add_row(*(str(int(c)) for c in counts))
    console.print(tk)
    if len(times):
        console.print(f"  tickets: {len(times)}, per hour over the first 48 h: {np.sum(times < 48) / 48:.2f}; "
                      f"95% of damage known by {np.quantile(np.r_[np.zeros(len(sc.initial_known)), times], 0.95):.1f} h")
    n_closed = int(sc.road_closed.sum())
    reopen = sc.road_reopen_h[sc.road_closed]
    console.print(f"  closed roads: {n_closed} of {fd.roads.n_edges} segments"
                  + (f", median reopening {np.median(reopen):.1f} h" if n_closed else ""))
    e = energized(fd, sc.damaged)
    crit_out = [ld.name for ld, on in zip(fd.loads, e.served_mask) if ld.critical and not on]
    console.print(f"  served at t=0: {e.served_kw:.0f} of {fd.total_load_kw:.0f} kW; critical loads out: "
                  f"{len(crit_out)} of {len(fd.critical_loads)}" + (f" ({', '.join(crit_out)})" if crit_out else ""))
    if plot is not None:
        from .hazards.plot import plot_scenario

        console.print(f"  map written to {plot_scenario(fd, sc, plot)}")


def _policy_options(policy: str, checkpoint: Optional[Path], feeder_name: str, milp_cap: Optional[float] = None) -> dict:
    """Constructor arguments for ``policy`` from the command line, checked here (one-line errors)."""
    if policy == "milp":
        if checkpoint is not None:
            fail("--checkpoint is for a learned method; 'milp' takes none")
        if milp_cap is None:
            return {}
        if not milp_cap > 0:
            fail(f"--milp-cap {milp_cap}: must be > 0 seconds")
        return {"time_limit_s": float(milp_cap)}
    if policy not in ("mappo", "imitation"):
        if checkpoint is not None:
            fail(f"--checkpoint is for a learned method (mappo, imitation); {policy!r} takes none")
        return {}
    from .models.checkpoint import CheckpointError, load_checkpoint, model_from_checkpoint
    from .policies import shipped_feeders, shipped_policy

    if checkpoint is None:
        shipped = shipped_policy(feeder_name, policy)
        if shipped is None:
            fail(f"{policy}: no policy ships for feeder {feeder_name!r} (shipped: "
                 f"{', '.join(shipped_feeders(policy)) or 'none'}); give --checkpoint PATH")
        try:
            load_checkpoint(shipped)
        except CheckpointError as exc:
            fail(f"{policy}: the shipped policy cannot run here: {exc}; give --checkpoint PATH")
        return {}
    try:
        model_from_checkpoint(load_checkpoint(checkpoint), checkpoint)  # the network too: a forged size fails here
    except (CheckpointError, FileNotFoundError, IsADirectoryError) as exc:
        fail(f"--checkpoint {exc}")
    return {"checkpoint": str(checkpoint.resolve())}


def _metrics_table(title: str, summary: dict) -> Table:
    from .policies import METRICS

    t = Table(title=title)
    t.add_column("metric")
    t.add_column("value", justify="right")
    for m in METRICS:
        if m.name in summary:
            t.add_row(m.header, m.fmt.format(summary[m.name]))
    return t


def _preset(name: str, flag: str = "--preset") -> str:
    from .sim.config import PRESETS

    if name not in PRESETS:
        fail(f"{flag} {name!r}: choose one of {', '.join(PRESETS)}")
    return name


def _study(preset: str, cells: str, scenarios: int, workers: int, out: Path, milp_cap: Optional[float],
           batch_envs: int, torch_threads: int, backend: str, address: Optional[str], methods=None) -> None:
    """``eval --preset paper|paper-rules``: every cell of the study, then Tables II-IV."""
    from .eval import TaskError, evaluate
    from .eval.report import format_frame
    from .eval.study import STUDIES, TITLES, paper_tables, parse_cells, save_study, study_configs, with_methods

    if preset not in STUDIES:
        fail(f"--preset {preset!r}: choose none or one of {', '.join(STUDIES)}")
    study = STUDIES[preset]
    if cells:
        try:
            study = parse_cells(cells, study)
        except ValueError as exc:
            fail(str(exc))
    if methods:
        study = with_methods(study, methods)
    if milp_cap is not None and not milp_cap > 0:
        fail(f"--milp-cap {milp_cap}: must be > 0 seconds")
    _writable_dir(out, "--out")
    for feeder, _ in study.cells:
        fd = _feeder(feeder)
        for m in study.methods:
            _policy_options(m, None, fd.name)  # the shipped policies exist for every feeder (one-line error)
    try:
        configs = study_configs(study, scenarios, workers, milp_cap_s=milp_cap, batch_envs=batch_envs,
                                torch_threads=torch_threads, backend=backend, address=address)
    except ValueError as exc:
        fail(str(exc))
    t0 = time.perf_counter()
    frames = []
    for cfg in configs:
        cell_dir = out / f"{cfg.feeder}_K{cfg.n_crews}"
        try:
            frames.append(evaluate(cfg, progress=True, partial=cell_dir / "results.partial.jsonl", resume=True))
        except (ValueError, BackendUnavailable) as exc:
            fail(str(exc))
        except TaskError as exc:
            fail(f"{exc}. Finished episodes are kept under {out}: run the same command again to continue", code=1)
        except KeyboardInterrupt:
            fail(f"interrupted; finished episodes are kept under {out}: run the same command again to continue",
                 code=130)
    import pandas as pd  # lazy: pandas is slow to import

    df = pd.concat(frames, ignore_index=True)
    wall = time.perf_counter() - t0
    paths = save_study(df, out, study, wall)
    for name, t in paper_tables(df).items():
        console.print(format_frame(t.reset_index(), title=TITLES[name])[0])
    console.print(f"study {study.name}: {len(configs)} cells, wall time {wall:.1f} s; tables in {paths['tables']}")


def _crews_and_fleet(crews: int, fleet: str, default_crews: int) -> tuple[int, tuple]:
    """``--fleet`` sets the crews (``--crews`` left at its default, or equal to the fleet's total)."""
    if not fleet:
        return crews, ()
    from .sim.config import parse_fleet

    try:
        f = parse_fleet(fleet)
    except ValueError as exc:
        fail(str(exc))
    total = sum(c for _, c in f)
    if crews not in (default_crews, total):
        fail(f"--fleet {fleet!r} has {total} crews but --crews is {crews}: give one of them, or both equal")
    return total, f


@app.command()
def simulate(
    feeder: str = typer.Option("ieee13", help="built-in feeder name, a feeder folder or an OpenDSS .dss file"),
    crews: int = typer.Option(3, min=1, help="number of crews K"),
    family: str = typer.Option("hurricane", help="hurricane | flood | combined | shifted"),
    seed: int = typer.Option(0, min=0, help="scenario seed"),
    policy: str = typer.Option("random", help="policy name (random, hold, greedy-value, switch-greedy, mappo, ...)"),
    record: Optional[Path] = typer.Option(None, help="write the event and decision log to this .jsonl file"),
    horizon_h: float = typer.Option(168.0, min=1.0, help="episode horizon (h)"),
    checkpoint: Optional[Path] = typer.Option(None, help="checkpoint for --policy mappo (default: the shipped one)"),
    torch_threads: int = typer.Option(1, min=1, help="torch intra-op threads for a learned policy"),
    preset: str = typer.Option("v2", help="simulator rules: v2 | paper (12 h shifts, line crews, the 0.2 rules)"),
    fleet: str = typer.Option("", help="crew types, e.g. line=4,tree=1,assess=1 (default: the preset's mix for --crews)"),
    protection: Optional[str] = typer.Option(None, help="sectionalizing | published (default: the feeder's setting)"),
) -> None:
    """Run one episode with a policy, show progress and print the metrics."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn  # lazy: rich.progress: keeps --help fast

    from .envs import env as make_env, make_config
    from .hazards import FAMILIES
    from .policies import available_policies, make_policy, run_episode
    from .replay import record_episode
    from .sim import SimConfig

    if family not in FAMILIES:
        fail(f"unknown family {family!r}; choose one of {', '.join(FAMILIES)}")
    if policy not in available_policies():
        fail(f"unknown policy {policy!r}; available: {', '.join(available_policies())}")
    if record is not None:
        _writable_file(record, "--record") if record.suffix == ".jsonl" else _writable_dir(record, "--record")
    fd = _feeder(feeder)
    crews, fleet_t = _crews_and_fleet(crews, fleet, 3)
    try:
        sim_cfg = SimConfig.preset(_preset(preset), n_crews=crews, horizon_h=horizon_h,
                                   **({"fleet": fleet_t} if fleet_t else {}))
        cfg = make_config(feeder, family=family, sim=sim_cfg, protection=protection).validate()
    except ValueError as exc:
        fail(str(exc))
    pol = make_policy(policy, **_policy_options(policy, checkpoint, fd.name))
    set_torch_threads(torch_threads)
    e = make_env(config=cfg)
    options = {"scenario_seed": seed, "family": family}
    with Progress(TextColumn("[bold]simulating[/]"), BarColumn(), TextColumn("{task.completed:.1f} / {task.total:.0f} h"),
                  TimeElapsedColumn(), console=err_console, transient=True) as prog:
        task = prog.add_task("sim", total=horizon_h)
        step = lambda t: prog.update(task, completed=t)  # noqa: E731
        if record is None:
            summary = run_episode(e, pol, options=options, on_step=step)
        else:
            summary, path = record_episode(e, pol, record, label=policy, options=options, on_step=step)
    sc = e.unwrapped.scenario
    console.print(f"[bold]{fd.name}[/] · {family} · seed {seed} · K={crews} · policy {policy} · "
                  f"{sc.n_damaged} damaged components")
    console.print(_metrics_table("Episode metrics", summary))
    if record is not None:
        console.print(f"  episode log (events and decisions) written to {path}")


@app.command()
def train(
    feeder: str = typer.Option("ieee13", help="feeder, or several for mixed-feeder training: ieee13,ieee123"),
    crews: str = typer.Option("3-9", help="crew counts sampled in training: a range 3-9, a list 3,6 or one 6"),
    family: str = typer.Option("mixed", help="mixed | hurricane | flood | combined | shifted"),
    algo: str = typer.Option("mappo", help="mappo (PPO, after any --bc-warmstart-updates) | bc (behaviour cloning "
                                          "only: --updates iterations of cloning --expert)"),
    updates: int = typer.Option(100, min=1, help="PPO updates (--algo bc: cloning iterations)"),
    out: Path = typer.Option(Path("runs/mappo"), help="run directory (config, command line, TensorBoard, checkpoints)"),
    resume: bool = typer.Option(False, help="continue the run in --out from its last checkpoint"),
    workers: int = typer.Option(2, min=0, help="rollout worker processes (0: in-process; --backend ray: Ray actors)"),
    episodes_per_update: int = typer.Option(8, min=1, help="episodes collected per update"),
    bc_warmstart_updates: int = typer.Option(0, min=0, help="behaviour-cloning iterations from --expert first"),
    expert: str = typer.Option("switch-greedy", help="policy imitated by behaviour cloning: switch-greedy | greedy-value | travel-aware | milp | hindsight | hindsight-milp | mappo | imitation | a checkpoint *.pt; or one per feeder, e.g. ieee13=a.pt,b.pt (b.pt on the other feeders)"),
    dagger: bool = typer.Option(False, help="behaviour-cloning iterations after the first let the learner act (DAgger)"),
    bc_aggregate: int = typer.Option(1, min=1, help="behaviour cloning fits the labelled decisions of the last N iterations (DAgger aggregation)"),
    soft_labels: float = typer.Option(0.0, min=0.0, help="behaviour cloning fits a trained expert's action distribution "
                                                     "at this softmax temperature (soft targets; 0: its action only)"),
    lr: float = typer.Option(3e-4, help="Adam learning rate"),
    entropy_coef: float = typer.Option(0.01, min=0.0, help="entropy bonus at the first update (decays to a tenth)"),
    value_coef: float = typer.Option(0.5, min=0.0, help="weight of the value loss (lower it when fine-tuning on a feeder with other returns)"),
    reward: str = typer.Option("", help="team reward weights changed from the defaults, e.g. crit_out_per_h=0.5 "
                                        "(ens_per_mwh, travel_per_km, idle_per_crew_h, violation, crit_restored, crit_out_per_h)"),
    temperature: float = typer.Option(1.0, help="softmax temperature of the sampled rollouts (PPO, DAgger); "
                                                "validation and evaluation play the most likely action"),
    curriculum: bool = typer.Option(False, help="start with one family and fewer crews, then widen"),
    eval_every: int = typer.Option(10, min=0, help="evaluate on validation seeds every N updates (0: never)"),
    eval_scenarios: int = typer.Option(8, min=1, help="validation scenarios per evaluation"),
    seed: int = typer.Option(0, min=0, help="training seed"),
    horizon_h: float = typer.Option(168.0, min=1.0, help="episode horizon (h)"),
    init_from: Optional[Path] = typer.Option(None, help="start from this checkpoint's weights (fine-tuning)"),
    encoder: str = typer.Option("gnn", help="gnn (message passing over feeder and roads) | mlp (each node alone: the ablation)"),
    memory: str = typer.Option("gru", help="gru (per-crew recurrent memory) | none (feed-forward: the ablation)"),
    critic: str = typer.Option("central", help="central (MAPPO: the critic pools the whole graph) | local (IPPO)"),
    rollout_envs: int = typer.Option(8, min=1, help="episodes each rollout worker plays at once (one batched forward)"),
    torch_threads: int = typer.Option(1, min=1, help="torch intra-op threads of the learner (rollout workers use 1)"),
    device: str = typer.Option("cpu", help="learner device: cpu, or cuda / cuda:N when a GPU is present"),
    backend: str = typer.Option("local", help=f"where the rollouts run: {' | '.join(BACKENDS)} (ray: rollout workers as Ray actors)"),
    address: Optional[str] = typer.Option(None, help="with --backend ray: auto | ray://host:port | host:port "
                                                      "(default: start a local Ray with --workers CPUs)"),
) -> None:
    """Train the shared GNN policy with MAPPO; keeps the best validation checkpoint."""
    _backend(backend, address)  # before torch loads: a bad option or a missing Ray fails at once
    if algo not in ("mappo", "bc"):
        fail(f"--algo {algo!r}: choose mappo or bc")
    if algo == "bc":
        if bc_warmstart_updates:
            fail("--algo bc clones for --updates iterations: leave --bc-warmstart-updates out")
        bc_warmstart_updates, updates = updates, 0
    from .models.checkpoint import CheckpointError  # lazy: loads torch
    from .train.cli import train_cli

    try:
        best = train_cli(out=out, feeder=feeder, crews=crews, resume=resume, command=" ".join(sys.argv),
                         init_from=str(init_from) if init_from else None, family=family, updates=updates,
                         workers=workers, episodes_per_update=episodes_per_update, seed=seed,
                         bc_warmstart_updates=bc_warmstart_updates, curriculum=curriculum, eval_every=eval_every,
                         eval_scenarios=eval_scenarios, horizon_h=horizon_h, expert=expert, dagger=dagger, lr=lr,
                         bc_aggregate=bc_aggregate, soft_labels=soft_labels, temperature=temperature,
                         entropy_coef_start=entropy_coef, entropy_coef_end=entropy_coef / 10.0,
                         value_coef=value_coef, reward=reward, encoder=encoder, memory=memory, critic=critic,
                         rollout_envs=rollout_envs, torch_threads=torch_threads, device=device,
                         backend=backend, address=address)
    except (ValueError, FileExistsError, FileNotFoundError, CheckpointError, BackendUnavailable) as exc:
        fail(str(exc))
    console.print(f"best checkpoint: {best}")


_DEFAULT_METHODS = "greedy-value,travel-aware,random"


@app.command("eval")
def eval_cmd(
    feeder: str = typer.Option("ieee13", help="built-in feeder name, a feeder folder or an OpenDSS .dss file"),
    crews: int = typer.Option(6, min=1, help="number of crews K"),
    methods: str = typer.Option(_DEFAULT_METHODS, help="comma-separated policy names (with --preset: the study's "
                                                       "seven unless given)"),
    family: str = typer.Option("mixed", help="mixed | hurricane | flood | combined | shifted"),
    scenarios: int = typer.Option(300, min=1, help="number of scenarios (first seeds of the split)"),
    split: str = typer.Option("test", help="train | validation | test"),
    seed_offset: int = typer.Option(0, min=0, help="skip this many seeds of the split first (fresh storms for a "
                                                   "second look at a choice)"),
    workers: int = typer.Option(2, min=1, help="parallel worker processes (--backend ray: CPUs of the local Ray)"),
    out: Path = typer.Option(Path("runs/eval"), help="folder for results.csv, run.json, tables and plots"),
    record_dir: Optional[Path] = typer.Option(None, help="record every episode as a replay file in this folder"),
    horizon_h: float = typer.Option(168.0, min=1.0, help="episode horizon (h)"),
    checkpoint: Optional[Path] = typer.Option(None, help="checkpoint for the mappo method (default: the shipped one)"),
    torch_threads: int = typer.Option(1, min=1, help="torch intra-op threads per worker (learned policies)"),
    batch_envs: int = typer.Option(8, min=1, help="episodes each worker plays at once; a learned policy acts on all in one forward"),
    resume: bool = typer.Option(False, help="skip the episodes an interrupted run with the same settings finished"),
    html: bool = typer.Option(False, "--html", help="with --record-dir: also write an HTML viewer beside each replay"),
    preset: str = typer.Option("none", help="none | paper (the paper's Tables II-IV: both feeders, crews swept, "
                                            "7 methods, v2 rules) | paper-rules (the same under the paper's rules)"),
    rules: str = typer.Option("v2", help="simulator rules: v2 | paper (12 h shifts, line crews, the 0.2 rules)"),
    cells: str = typer.Option("", help="with --preset: only these cells, e.g. 'ieee13:3,6;ieee123:12'"),
    milp_cap: Optional[float] = typer.Option(None, help="milp: per-replan time cap in s (default 1; --preset paper: 30)"),
    fleet: str = typer.Option("", help="crew types, e.g. line=4,tree=1,assess=1 (default: the preset's mix for --crews)"),
    protection: Optional[str] = typer.Option(None, help="sectionalizing | published (default: the feeder's setting)"),
    limit_rule: Optional[str] = typer.Option(None, help="no-worse | strict: whether a closing or re-fusing may leave the "
                                                        "lit part outside the LinDistFlow limits when it worsens no "
                                                        "violation (default: the rules' own: v2 no-worse, paper strict)"),
    backend: str = typer.Option("local", help=f"where the episodes run: {' | '.join(BACKENDS)} (ray: pip install -e \".\\[ray]\")"),
    address: Optional[str] = typer.Option(None, help="with --backend ray: auto | ray://host:port | host:port "
                                                      "(default: start a local Ray with --workers CPUs)"),
) -> None:
    """Run every method on exactly the same scenarios and report Table II-style statistics.

    Add ``hindsight`` to --methods for the hindsight incumbent and bound (a hindsight-bound row and
    a gap-to-bound column). ``--preset paper`` runs the paper's whole study instead (see
    ``marl_restore.eval.study``)."""
    from .eval import EvalConfig, TaskError, evaluate, save_results
    from .eval.report import format_frame, format_table
    from .eval.stats import format_paired, iqm_table, paired_comparison, per_family_table, summary_table

    if html and record_dir is None:
        fail("--html writes a viewer beside each replay: give --record-dir too")
    _backend(backend, address)
    started = time.time()
    if preset != "none":
        chosen = None if methods == _DEFAULT_METHODS else _names(methods)
        _study(preset, cells, scenarios, workers, out, milp_cap, batch_envs, torch_threads, backend, address, chosen)
        return
    if cells:
        fail("--cells selects cells of a --preset study: give --preset paper or paper-rules")
    names = _names(methods)
    _writable_dir(out, "--out")
    if record_dir is not None:
        _writable_dir(record_dir, "--record-dir")
    fd = _feeder(feeder)
    options = {m: o for m in names if (o := _policy_options(m, checkpoint if m == "mappo" else None, fd.name,
                                                              milp_cap if m == "milp" else None))}
    if milp_cap is not None and "milp" not in names:
        fail("--milp-cap is for the milp method, which is not in --methods")
    if checkpoint is not None and "mappo" not in names:
        fail("--checkpoint is for the mappo method, which is not in --methods")
    crews, fleet_t = _crews_and_fleet(crews, fleet, 6)
    cfg = EvalConfig(feeder=feeder, n_crews=crews, methods=names, family=family, n_scenarios=scenarios, split=split,
                     seed_offset=seed_offset, workers=workers, horizon_h=horizon_h,
                     record_dir=str(record_dir) if record_dir else None,
                     policy_options=options, torch_threads=torch_threads, preset=_preset(rules, "--rules"), fleet=fleet_t,
                     protection=protection, limit_rule=limit_rule, batch_envs=batch_envs, backend=backend,
                     address=address)
    try:
        cfg.validate()
    except ValueError as exc:
        fail(str(exc))
    t0 = time.perf_counter()
    partial = out / "results.partial.jsonl"
    try:
        df = evaluate(cfg, progress=True, partial=partial, resume=resume)
    except (ValueError, BackendUnavailable) as exc:
        fail(str(exc))
    except TaskError as exc:
        fail(f"{exc}. The other episodes are kept in {partial}: fix the cause and run the same command with "
             "--resume", code=1)
    except KeyboardInterrupt:
        fail(f"interrupted; the finished episodes are kept in {partial}: run the same command with --resume to "
             "continue", code=130)
    wall = time.perf_counter() - t0
    paths = save_results(df, cfg, out)
    title = f"{feeder}, K={crews}, {family}, {scenarios} scenarios ({split}{_from_offset(seed_offset)})"
    console.print(format_table(summary_table(df), title=f"{title}: median [25th-75th pct]")[0])
    if df["family"].nunique() > 1:
        console.print(format_table(per_family_table(df), title="By family")[0])
    iq = iqm_table(df)
    console.print(format_frame(iq[["n", "IQM [95% CI]"]],
                               title="ENS (MWh) interquartile mean [95% bootstrap CI]")[0])
    if len(cfg.methods) > 1:
        console.print(format_frame(format_paired(paired_comparison(df, "ens_mwh")), title="Paired ENS comparison")[0])
    console.print(f"wall time {wall:.1f} s; results in {paths['results'].parent}")
    if html:
        _write_viewers(record_dir, since=started - 1.0)


@app.command("select")
def select_cmd(
    paths: list[Path] = typer.Argument(..., help="training run folders (their candidates/*.pt) and checkpoint files"),
    feeder: str = typer.Option("ieee13", help="built-in feeder name, a feeder folder or an OpenDSS .dss file"),
    crews: int = typer.Option(6, min=1, help="number of crews K"),
    family: str = typer.Option("mixed", help="mixed | hurricane | flood | combined | shifted"),
    scenarios: int = typer.Option(100, min=1, help="number of scenarios (first seeds of the split)"),
    split: str = typer.Option("validation", help="validation | train (never test: it is for reporting the choice)"),
    seed_offset: int = typer.Option(0, min=0, help="skip this many seeds of the split first (to confirm a "
                                                   "shortlist on storms it was not chosen on)"),
    by: str = typer.Option("total-ens", help="total-ens | median-ens | median-t95 | crit-out (critical load-hours out; ties broken by total ENS)"),
    baselines: str = typer.Option("", help="comma-separated policies ranked with the checkpoints on the same storms, "
                                           "e.g. milp,greedy-value"),
    workers: int = typer.Option(2, min=1, help="parallel worker processes"),
    horizon_h: float = typer.Option(168.0, min=1.0, help="episode horizon (h)"),
    torch_threads: int = typer.Option(1, min=1, help="torch intra-op threads per worker"),
    copy_to: Optional[Path] = typer.Option(None, help="copy the chosen checkpoint to this file"),
    out: Optional[Path] = typer.Option(None, help="folder for ranking.csv, ranking.md, ranking.png and results.csv (the per-episode rows)"),
) -> None:
    """Rank checkpoints on the same storms, more of them than training's validation: every
    candidate a run kept (``RUN/candidates/``) or any checkpoint files, with paired tests against
    the leader."""
    import pandas as pd  # lazy: pandas is slow to import

    from .eval import EvalConfig
    from .eval.report import format_frame
    from .eval.select import RANK_BY, best_checkpoint, candidate_files, rank_checkpoints, ranking_plot
    from .models.checkpoint import CheckpointError

    if by not in RANK_BY:
        fail(f"--by {by!r}: choose one of {', '.join(RANK_BY)}")
    if split == "test":
        fail("--split test: choose on the validation (or train) storms; the test storms are for reporting the "
             "chosen checkpoint (marl-restore eval --checkpoint)")
    try:
        files = candidate_files(paths)
    except FileNotFoundError as exc:
        fail(str(exc))
    if copy_to is not None:
        _writable_file(copy_to, "--copy-to")
    if out is not None:
        _writable_dir(out, "--out")
    _feeder(feeder)
    cfg = EvalConfig(feeder=feeder, n_crews=crews, family=family, n_scenarios=scenarios, split=split,
                     seed_offset=seed_offset, workers=workers, horizon_h=horizon_h, torch_threads=torch_threads)
    try:
        cfg.validate()
        results, ranking = rank_checkpoints(files, cfg, by=by, baselines=_names(baselines))
    except (CheckpointError, ValueError) as exc:
        fail(str(exc))

    def share(v):
        return "-" if math.isnan(v) else f"{100 * v:.0f}%"

    show = pd.DataFrame({  # totals in full: candidates a fraction of a per cent apart must not print alike
        "update": ["-" if pd.isna(u) else str(u) for u in ranking["update"]], "n": ranking["n"].astype(str),
        "total ENS (MWh)": [f"{v:,.1f}" for v in ranking["total_ens_mwh"]],
        "median ENS": [f"{v:,.2f}" for v in ranking["median_ens_mwh"]],
        "median t95 (min)": [f"{v:,.0f}" for v in ranking["median_crit_t95_min"]],
        "crit out (load-h)": [f"{v:,.0f}" for v in ranking["total_crit_out_h"]],
        "p ENS": ["-" if math.isnan(v) else f"{v:.2g}" for v in ranking["p_ens"]],
        "leader better": [share(v) for v in ranking["leader_better"]],
        "leader worse": [share(v) for v in ranking["leader_worse"]],
        "t95 vs leader [95% CI]": ["-" if math.isnan(d) else f"{d:+,.0f} [{lo:+,.0f}, {hi:+,.0f}]"
                                   for d, lo, hi in ranking[["t95_diff_min", "t95_diff_lo", "t95_diff_hi"]].to_numpy()],
    }).set_axis(ranking["candidate"].rename("candidate"))
    what = f"{len(files)} checkpoints" + (" and baselines" if baselines else "")
    table, md = format_frame(show, title=f"{what} on {feeder} K={crews} {family}, {scenarios} {split} storms"
                                         f"{_from_offset(seed_offset)}, ranked by {by} (ENS in MWh; p and shares: "
                                         "paired against the leader)")
    console.print(table)
    best = best_checkpoint(ranking)
    console.print(f"chosen: {best}")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        ranking.to_csv(out / "ranking.csv", index=False)
        results.to_csv(out / "results.csv", index=False)
        (out / "ranking.md").write_text(md + "\n", encoding="utf-8")
        ranking_plot(results, ranking, out / "ranking.png")
        console.print(f"ranking and per-episode rows in {out}")
    if copy_to is not None:
        copy_to.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(best, copy_to)
        console.print(f"copied to {copy_to}")


def _from_offset(seed_offset: int) -> str:
    """`` from seed N`` for a title when the storms do not start at the split's first seed."""
    return f" from seed {seed_offset}" if seed_offset else ""


def _write_viewers(record_dir: Path, since: float) -> None:
    """An HTML viewer beside each replay in ``record_dir`` written since ``since`` (this run's)."""
    from rich.progress import track  # lazy: rich.progress: keeps --help fast

    from .replay import ReplayFormatError
    from .replay.viewer import ViewerError, write_viewer

    fresh = [p for p in sorted(record_dir.glob("*.jsonl")) if p.stat().st_mtime >= since]
    try:
        for p in track(fresh, description="viewers", console=err_console, transient=True):
            write_viewer([p])
    except (ReplayFormatError, ViewerError) as exc:
        fail(str(exc))
    console.print(f"{len(fresh)} HTML viewers written beside the replays in {record_dir}")


@app.command()
def replay(
    file: Path = typer.Argument(..., help="a recorded episode (.jsonl)"),
    agent: Optional[str] = typer.Option(None, help="show one crew's decisions, e.g. crew_3"),
    at: Optional[float] = typer.Option(None, help="show the state at this time (h)"),
    plot: Optional[Path] = typer.Option(None, help="write a Gantt chart of crews and the served load to this PNG"),
    limit: int = typer.Option(40, min=1, help="rows of the timeline / decisions to show"),
) -> None:
    """Inspect a recorded episode: summary and timeline, one crew, the state at a time, a Gantt chart."""
    from .replay import ReplayFormatError, load_replay

    if at is not None and not (math.isfinite(at) and at >= 0):
        fail(f"--at {at}: give a time in hours >= 0")
    if plot is not None:
        _writable_file(plot, "--plot")
    try:
        rep = load_replay(file)
    except (ReplayFormatError, FileNotFoundError, IsADirectoryError) as exc:
        fail(str(exc))
    try:
        _show_replay(rep, agent, at, plot, limit)
    except (KeyError, TypeError, ValueError) as exc:  # a well-formed file whose records do not fit together
        fail(f"{file}: the replay's records are inconsistent ({type(exc).__name__}: {exc})")


def _show_replay(rep, agent, at, plot, limit) -> None:
    h = rep.header
    console.print(f"[bold]{h['feeder']}[/] · {h['family']} · seed {h['scenario_seed']} · {h.get('label', '')} · "
                  f"K={h.get('n_crews')} · version {h.get('library_version')}")
    console.print(_metrics_table("Episode summary", rep.summary))
    if agent is None and at is None:
        tl = rep.timeline()
        t = Table(title=f"Timeline (first {limit} of {len(tl)} events)")
        for c in ("t (h)", "event", "crew", "detail"):
            t.add_column(c)
        for _, e in tl.head(limit).iterrows():
            crew = "" if e.get("crew") is None or e.get("crew") != e.get("crew") else f"crew_{int(e['crew'])}"
            detail = e.get("name") if isinstance(e.get("name"), str) else (e.get("switch") or "")
            t.add_row(f"{e['t_h']:.2f}", str(e["event"]), crew, str(detail if detail == detail else ""))
        console.print(t)
    if agent is not None:
        d = rep.agent(agent)
        if d.empty:
            fail(f"no decisions for {agent!r}; crews are crew_0..crew_{int(h.get('n_crews', 1)) - 1}")
        t = Table(title=f"{agent}: {len(d)} decisions")
        for c in ("t (h)", "status", "feasible", "chosen", "ETA (h)", "value (kW)", "reward since", "greedy would",
                  "top-k"):
            t.add_column(c)
        for _, r in d.head(limit).iterrows():
            eta = r.get("eta_h")
            val = r.get("marginal_value_kw")
            topk = r.get("top_k") if isinstance(r.get("top_k"), list) else []
            t.add_row(f"{r['t_h']:.2f}", str(r["status"]), str(r["n_feasible"]), str(r["meaning"]),
                      f"{eta:.2f}" if eta == eta and eta is not None else "",
                      f"{val:.0f}" if val == val and val is not None else "", f"{r['reward_since_last']:.2f}",
                      "" if r.get("agrees_with_greedy") else str(r.get("greedy_meaning")),
                      "; ".join(f"{m} {p:.2f}" for _, p, m in topk[:3]))
        console.print(t)
    if at is not None:
        st = rep.state_at(at)
        console.print(f"state at t={at:.2f} h: energized {100 * st['energized_share']:.1f} %")
        console.print(f"  known, unrepaired ({len(st['known_unrepaired'])}): {', '.join(st['known_unrepaired'][:20])}")
        console.print(f"  unknown, unrepaired ({len(st['unknown_unrepaired'])}): "
                      f"{', '.join(st['unknown_unrepaired'][:20])}")
        console.print(f"  repaired ({len(st['repaired'])})")
        console.print("  crews: " + ", ".join(f"{c} {s}" for c, s in st["crews"].items()))
    if plot is not None:
        console.print(f"  Gantt chart written to {rep.plot(plot)}")


@app.command()
def view(
    files: list[Path] = typer.Argument(..., help="a recorded episode (.jsonl), or two of one scenario to compare"),
    out: Optional[Path] = typer.Option(None, help="HTML file to write (default: beside the first replay, .html)"),
    feeder: Optional[str] = typer.Option(None, help="feeder folder, when the replay's feeder is not built in"),
) -> None:
    """Write a self-contained HTML viewer of an episode (map, crews, served load, Gantt, decisions)."""
    from .replay import ReplayFormatError
    from .replay.viewer import ViewerError, write_viewer

    try:
        path = write_viewer(files, out, feeder=feeder)
    except (ReplayFormatError, ViewerError, FileNotFoundError) as exc:
        fail(str(exc))
    console.print(f"viewer written to {path} ({path.stat().st_size / 1e6:.2f} MB); open it in a browser")


def main() -> None:  # console-script entry point
    """Run the CLI; every error, usage errors included, is one line on stderr and a non-zero exit."""
    install_sigterm_as_interrupt()
    try:
        rc = app(standalone_mode=False)
    except typer.TyperException as exc:  # a bad option value or a missing argument
        err_console.print(f"[bold red]error:[/] {' '.join(exc.format_message().split())} (see --help)")
        sys.exit(getattr(exc, "exit_code", 2))
    except (KeyboardInterrupt, typer.Abort):
        sys.exit(130)
    sys.exit(rc if isinstance(rc, int) else 0)


if __name__ == "__main__":
    main()
