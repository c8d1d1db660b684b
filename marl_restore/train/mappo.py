"""MAPPO with parameter sharing over crews, read top to bottom (CleanRL style).

Per update: collect ``episodes_per_update`` episodes in worker processes (:mod:`.rollout`),
turn every crew's trajectory into advantages with semi-MDP GAE (:func:`.gae.compute_gae`),
then ``epochs`` passes of minibatches of recurrent chunks (``chunk_len`` consecutive decisions of
one crew, the GRU re-run from the stored state at the chunk start; evaluated in one encoder pass,
a GRU scan and one pass of the heads, :func:`.batch.evaluate_chunks`) with the clipped policy
objective, a clipped value loss on normalised returns, an entropy bonus (linear schedule) and
gradient clipping. Decisions whose mask allowed only HOLD (``active`` = 0) carry no policy
gradient and no entropy term. An optional behaviour-cloning warm start fits the actions of an
expert heuristic (``TrainConfig.expert``, ``switch-greedy`` by default) first. TensorBoard also
gets the learner's resident and peak memory (``charts/rss_mb``, ``charts/peak_rss_mb``).
"""

from __future__ import annotations

import json
import math
import shlex
import shutil
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter

from .. import __version__
from .._atomic import atomic_open
from ..models.policy_net import RestorationPolicyNet
from ..models.checkpoint import CANDIDATES, load_checkpoint, model_from_checkpoint, save_checkpoint
from .batch import RolloutBatch, evaluate_chunks
from .batch import build_batch as _build_batch
from .config import TrainConfig
from .dataset import load_dataset, save_dataset
from .rollout import RolloutPool, eval_tasks, graph_edges_for, sample_tasks

__all__ = ["train", "RunningMeanStd", "RolloutBatch", "build_batch", "ppo_update", "evaluate_policy"]

#: TrainConfig fields that may change when resuming a run (everything else must match)
RESUMABLE_CHANGES = ("updates", "workers", "rollout_envs", "eval_every", "eval_scenarios", "eval_crews", "torch_threads",
                     "device", "backend", "address")


class RunningMeanStd:
    """Running mean / variance of returns (parallel-variance update); the critic predicts
    ``(R - mean) / std``."""

    def __init__(self, eps: float = 1e-4):
        self.mean, self.var, self.count = 0.0, 1.0, eps

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, np.float64)
        if x.size == 0:
            return
        bm, bv, bc = float(x.mean()), float(x.var()), x.size
        delta, tot = bm - self.mean, self.count + bc
        self.mean += delta * bc / tot
        self.var = (self.var * self.count + bv * bc + delta ** 2 * self.count * bc / tot) / tot
        self.count = tot

    @property
    def std(self) -> float:
        return math.sqrt(max(self.var, 1e-8))

    def normalize(self, x):
        return (x - self.mean) / self.std

    def denormalize(self, x):
        return x * self.std + self.mean

    def state(self) -> dict:
        return {"mean": float(self.mean), "var": float(self.var), "count": float(self.count)}

    def load(self, s: dict) -> "RunningMeanStd":
        self.mean, self.var, self.count = float(s["mean"]), float(s["var"]), float(s["count"])
        return self


def build_batch(results: list[dict], cfg: TrainConfig, vnorm: RunningMeanStd) -> RolloutBatch:
    """GAE per crew trajectory, decision groups and chunks (:func:`.batch.build_batch`)."""
    return _build_batch(results, cfg, vnorm, partial(graph_edges_for, cfg))


def ppo_update(net, optimizer, batch: RolloutBatch, cfg: TrainConfig, vnorm: RunningMeanStd, ent_coef: float,
               rng: np.random.Generator, bc: bool = False) -> dict:
    """``epochs`` passes of minibatches of chunks. With ``bc`` the policy loss is the
    cross-entropy of the expert's actions (behaviour cloning; of its action distributions where
    the batch has soft targets, ``batch.expert_probs``) instead of the PPO objective.
    Runs on the device of ``net``'s parameters."""
    device = next(net.parameters()).device
    targets = torch.as_tensor(vnorm.normalize(batch.returns.numpy().astype(np.float64)), dtype=torch.float32,
                              device=device)
    batch = batch.to(device)
    chunks_per_mb = max(1, cfg.minibatch_size // cfg.chunk_len)
    actions = batch.expert if bc else batch.actions
    sums = {k: 0.0 for k in ("policy", "value", "entropy", "approx_kl", "clip_frac", "accuracy")}
    n_mb = 0
    for _ in range(cfg.epochs):
        order = rng.permutation(len(batch.chunks))
        for s in range(0, len(order), chunks_per_mb):
            # PPO's ratio is against the behaviour policy, which sampled at cfg.temperature; cloning fits the logits
            soft = bc and batch.expert_probs is not None
            idx, logp, ent, v, *tll = evaluate_chunks(net, batch, order[s:s + chunks_per_mb], actions,
                                                      1.0 if bc else cfg.temperature,
                                                      batch.expert_probs if soft else None)
            act = batch.active[idx].float()
            n_act = act.sum().clamp(min=1.0)
            if bc:  # the cross-entropy of the expert's action, or of its distribution (soft targets)
                pg_loss = -((tll[0] if soft else logp) * act).sum() / n_act
                with torch.no_grad():
                    approx_kl = clip_frac = torch.tensor(0.0, device=device)
            else:
                adv = batch.advantages[idx]
                if act.sum() > 1:
                    m = adv[act.bool()].mean()
                    sd = adv[act.bool()].std()
                    adv = (adv - m) / (sd + 1e-8)
                log_ratio = logp - batch.old_logp[idx]
                ratio = log_ratio.exp()
                pg = torch.max(-adv * ratio, -adv * ratio.clamp(1 - cfg.clip, 1 + cfg.clip))
                pg_loss = (pg * act).sum() / n_act
                with torch.no_grad():
                    approx_kl = (((ratio - 1) - log_ratio) * act).sum() / n_act
                    clip_frac = (((ratio - 1).abs() > cfg.clip).float() * act).sum() / n_act
            tgt, old_v = targets[idx], batch.old_value[idx]
            if cfg.value_clip > 0:
                v_clip = old_v + (v - old_v).clamp(-cfg.value_clip, cfg.value_clip)
                v_loss = 0.5 * torch.max((v - tgt) ** 2, (v_clip - tgt) ** 2).mean()
            else:
                v_loss = 0.5 * ((v - tgt) ** 2).mean()
            entropy = (ent * act).sum() / n_act
            loss = pg_loss + cfg.value_coef * v_loss - (0.0 if bc else ent_coef) * entropy
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
            optimizer.step()
            if bc:
                with torch.no_grad():
                    out_acc = (logp > math.log(0.5)).float()  # expert action holds most of the mass
                    sums["accuracy"] += float((out_acc * act).sum() / n_act)
            sums["policy"] += float(pg_loss.detach())
            sums["value"] += float(v_loss.detach())
            sums["entropy"] += float(entropy.detach())
            sums["approx_kl"] += float(approx_kl)
            sums["clip_frac"] += float(clip_frac)
            n_mb += 1
    out = {k: v / max(n_mb, 1) for k, v in sums.items()}
    y, yhat = batch.returns.cpu().numpy(), batch.values_real
    var_y = float(np.var(y)) if y.size else 0.0
    out["explained_variance"] = float("nan") if var_y == 0 else 1.0 - float(np.var(y - yhat)) / var_y
    return out


def evaluate_policy(pool: RolloutPool, net, cfg: TrainConfig) -> dict:
    """Greedy episodes on the validation seeds: mean team reward, mean ENS and mean critical t95."""
    res = pool.run(net, eval_tasks(cfg), cfg)
    return {**_episode_means(res), "episodes": res}


def _memory_mb() -> tuple[float, float]:
    """This process's resident and peak resident memory (MB; ``/proc``, NaN where it has none)."""
    out = {"VmRSS": math.nan, "VmHWM": math.nan}
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                key, _, val = line.partition(":")
                if key in out:
                    out[key] = int(val.split()[0]) / 1024.0
    except OSError:
        pass
    return out["VmRSS"], out["VmHWM"]


def _episode_means(results) -> dict:
    def m(key):
        vals = np.array([r["metrics"][key] for r in results], float)
        vals = vals[np.isfinite(vals)]
        return float(vals.mean()) if vals.size else float("nan")

    return {"ens_mwh": m("ens_mwh"), "crit_t95_min": m("crit_t95_min"), "crit_out_h": m("crit_out_h"),
            "travel_km": m("travel_km"), "reward": m("reward")}


def _check_resume(saved: TrainConfig, cfg: TrainConfig, out: Path) -> None:
    a, b = saved.to_dict(), cfg.to_dict()
    diff = [k for k in a if k not in RESUMABLE_CHANGES and a[k] != b.get(k)]
    if diff:
        raise ValueError(f"{out}: cannot resume with a different configuration; changed: "
                         + ", ".join(f"{k} ({a[k]!r} -> {b[k]!r})" for k in diff)
                         + f". Only {', '.join(RESUMABLE_CHANGES)} may change on resume.")


def _rng_state(rng: np.random.Generator) -> dict:
    """The generator's state as builtins a ``weights_only`` checkpoint can hold (128-bit ints as strings)."""
    st = rng.bit_generator.state
    return {"bit_generator": st["bit_generator"], "state": {k: str(v) for k, v in st["state"].items()},
            "has_uint32": int(st["has_uint32"]), "uinteger": int(st["uinteger"])}


def _set_rng_state(rng: np.random.Generator, saved: dict) -> None:
    rng.bit_generator.state = {"bit_generator": saved["bit_generator"],
                               "state": {k: int(v) for k, v in saved["state"].items()},
                               "has_uint32": int(saved["has_uint32"]), "uinteger": int(saved["uinteger"])}


#: what a run writes before its first checkpoint (a folder holding only these is a failed start)
_BOOTSTRAP = {"config.json", "command.txt", "tb"}


def _failed_start(out: Path) -> bool:
    """The folder holds only the files a run writes before its first checkpoint."""
    return {p.name for p in out.iterdir()} <= _BOOTSTRAP


def _progress(enabled: bool):
    if not enabled:
        return None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn  # lazy: rich.progress only with a progress bar

    return Progress(TextColumn("[bold]MAPPO"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TimeRemainingColumn(), TextColumn("{task.fields[info]}"))


def train(cfg: TrainConfig, out_dir, resume: bool = False, progress: bool = True, command: str | None = None,
          init_from: str | Path | None = None) -> Path:
    """Train MAPPO; returns the path of the best (validation) checkpoint.

    ``init_from`` starts a new run from the weights (and value normaliser) of another checkpoint,
    e.g. to fine-tune a policy trained on one feeder on another.

    The run directory gets ``config.json``, ``command.txt``, ``tb/`` (TensorBoard), ``last.pt``
    (every update), ``best.pt`` (best ``eval/reward``; the latest when ``eval_every`` is 0) and
    ``candidates/update_NNNN.pt``: the weights at every validation (no optimizer state). The
    in-training validation is a few storms; ``marl-restore select`` re-ranks the candidates on more.

    Raises:
        FileExistsError: ``out_dir`` exists and is not empty, and ``resume`` is False.
        FileNotFoundError: ``resume`` without ``out_dir/last.pt``.
        ValueError: an invalid config, or resuming with changed settings.
    """
    cfg = cfg.validate()
    out = Path(out_dir)
    ck = None
    for tmp in out.glob(".*.tmp") if out.is_dir() else ():  # left by a save that was killed
        tmp.unlink()
    if resume:
        last = out / "last.pt"
        if not last.is_file():
            raise FileNotFoundError(f"{out}: nothing to resume (no last.pt); start without resume=True")
        ck = load_checkpoint(last)
        _check_resume(TrainConfig.from_dict(ck["train_config"]), cfg, out)
    elif out.exists() and any(out.iterdir()):
        if not _failed_start(out):
            raise FileExistsError(f"{out}: run directory exists and is not empty; pass resume=True (--resume) to "
                                  "continue it from last.pt, or choose a new --out")
        shutil.rmtree(out / "tb", ignore_errors=True)  # a run that died before its first checkpoint: start over
    out.mkdir(parents=True, exist_ok=True)
    with atomic_open(out / "config.json", "w", encoding="utf-8") as fh:
        fh.write(json.dumps({"marl_restore_version": __version__, "train_config": cfg.to_dict()}, indent=2) + "\n")
    cmd = command if command is not None else shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])
    with open(out / "command.txt", "a") as fh:
        fh.write(cmd + "\n")

    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    device = torch.device(cfg.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"TrainConfig.device = {cfg.device!r}: torch sees no CUDA device here; use 'cpu'")
    net = RestorationPolicyNet(**cfg.model_kwargs()).to(device)
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr, eps=1e-5)
    vnorm = RunningMeanStd()
    start, best = 1, -math.inf
    if init_from is not None and ck is None:
        src = load_checkpoint(init_from)
        src_net = model_from_checkpoint(src, init_from)
        if src_net.config() != net.config():
            raise ValueError(f"{init_from}: model config {src_net.config()} differs from this run's {net.config()}")
        net.load_state_dict(src_net.state_dict())
        if "value_norm" in src.get("extra", {}):
            vnorm.load(src["extra"]["value_norm"])
    if ck is not None:
        net.load_state_dict(model_from_checkpoint(ck, out / "last.pt").state_dict())
        optimizer.load_state_dict(ck["optimizer"])
        vnorm.load(ck["extra"]["value_norm"])
        start = int(ck["update"]) + 1
        best = -math.inf if ck["best_metric"] is None else float(ck["best_metric"])
    tb = out / "tb"
    writer = SummaryWriter(str(tb))
    print(f"TensorBoard logs: {tb}  (tensorboard --logdir {tb})")
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))
    if ck is not None and "rng" in ck["extra"]:  # every random stream continues where the saved run stopped
        _set_rng_state(rng, ck["extra"]["rng"])
        torch.set_rng_state(ck["extra"]["torch_rng"])
    pool = RolloutPool(cfg.workers, backend=cfg.backend, address=cfg.address)
    bar = _progress(progress)

    def extra():
        return {"value_norm": vnorm.state(), "reward_scale": float(cfg.reward_scale), "rng": _rng_state(rng),
                "torch_rng": torch.get_rng_state()}

    def validate(step: int) -> dict:
        """Greedy episodes on the validation seeds, logged at ``step``; the weights are kept as a candidate."""
        ev = evaluate_policy(pool, net, cfg)
        writer.add_scalar("eval/reward", ev["reward"], step)
        writer.add_scalar("eval/ens_mwh", ev["ens_mwh"], step)
        writer.add_scalar("eval/crit_t95_min", ev["crit_t95_min"], step)
        writer.add_scalar("eval/crit_out_h", ev["crit_out_h"], step)
        # weights only (no optimizer state): for re-ranking on more storms (``marl-restore select``)
        save_checkpoint(out / CANDIDATES / f"update_{step:04d}.pt", net, None, cfg, step, ev["reward"], extra())
        return ev

    try:
        if bar is not None:
            bar.start()
        # ---------------------------------------------------------------- behaviour-cloning warm start
        if ck is None and cfg.bc_warmstart_updates:
            bt = bar.add_task("bc", total=cfg.bc_warmstart_updates, info="behaviour cloning") if bar else None
            for i in range(1, cfg.bc_warmstart_updates + 1):
                learner_acts = cfg.dagger and (i > 1 or init_from is not None)
                results = pool.run(net, sample_tasks(cfg, i, mode="sample" if learner_acts else "expert"), cfg)
                save_dataset(results, out / "bc_data" / f"iter_{i:03d}.npz")
                # DAgger's aggregation: this iteration's labels and those of the last ones, read back
                results = [r for j in range(max(1, i - cfg.bc_aggregate + 1), i + 1)
                           for r in load_dataset(out / "bc_data" / f"iter_{j:03d}.npz")]
                batch = build_batch(results, cfg, vnorm)
                vnorm.update(batch.returns.numpy())
                st = ppo_update(net, optimizer, batch, cfg, vnorm, 0.0, rng, bc=True)
                writer.add_scalar("bc/cross_entropy", st["policy"], i)
                writer.add_scalar("bc/accuracy", st["accuracy"], i)
                writer.add_scalar("bc/value", st["value"], i)
                if bar is not None:
                    bar.update(bt, advance=1, info=f"ce {st['policy']:.3f} acc {st['accuracy']:.2f}")
            if cfg.eval_every:  # the cloned policy is a candidate too (update 0): PPO may not improve on it
                best = validate(0)["reward"]
                save_checkpoint(out / "best.pt", net, optimizer, cfg, 0, best, extra())
        elif ck is None and init_from is not None and cfg.eval_every and cfg.updates:
            # fine-tuning: the starting weights are the first candidate (update 0), and the curve starts there
            best = validate(0)["reward"]
            save_checkpoint(out / "best.pt", net, optimizer, cfg, 0, best, extra())
        # ---------------------------------------------------------------- PPO
        task = bar.add_task("ppo", total=cfg.updates, completed=start - 1, info="") if bar and cfg.updates else None
        for update in range(start, cfg.updates + 1):
            t0 = time.perf_counter()
            results = pool.run(net, sample_tasks(cfg, update, label=False), cfg)  # PPO needs no expert labels
            t_collect = time.perf_counter() - t0
            batch = build_batch(results, cfg, vnorm)
            vnorm.update(batch.returns.numpy())
            ent_coef = cfg.entropy_coef(update)
            st = ppo_update(net, optimizer, batch, cfg, vnorm, ent_coef, rng)
            t_total = time.perf_counter() - t0
            ep = _episode_means(results)
            n_dec = sum(r["metrics"]["decisions"] for r in results)
            for k in ("policy", "value", "entropy", "approx_kl", "clip_frac", "explained_variance"):
                writer.add_scalar(f"losses/{k}", st[k], update)
            writer.add_scalar("charts/episode_ens_mwh", ep["ens_mwh"], update)
            writer.add_scalar("charts/crit_t95_min", ep["crit_t95_min"], update)
            writer.add_scalar("charts/crit_out_h", ep["crit_out_h"], update)
            writer.add_scalar("charts/travel_km", ep["travel_km"], update)
            writer.add_scalar("charts/episode_reward", ep["reward"], update)
            writer.add_scalar("charts/decisions_per_s", n_dec / max(t_collect, 1e-9), update)
            writer.add_scalar("charts/updates_decisions_per_s", n_dec / max(t_total, 1e-9), update)
            writer.add_scalar("charts/entropy_coef", ent_coef, update)
            rss, peak = _memory_mb()
            writer.add_scalar("charts/rss_mb", rss, update)
            writer.add_scalar("charts/peak_rss_mb", peak, update)
            info = f"ENS {ep['ens_mwh']:.1f} MWh  ent {st['entropy']:.2f}  kl {st['approx_kl']:.3f}  " \
                   f"{n_dec / max(t_collect, 1e-9):.0f} dec/s"
            metric = None
            if cfg.eval_every and (update % cfg.eval_every == 0 or update == cfg.updates):
                ev = validate(update)
                metric = ev["reward"]
                info += f"  eval ENS {ev['ens_mwh']:.1f}"
            if metric is not None and metric > best:
                best = metric
                save_checkpoint(out / "best.pt", net, optimizer, cfg, update, best, extra())
            save_checkpoint(out / "last.pt", net, optimizer, cfg, update, None if best == -math.inf else best, extra())
            writer.flush()
            if task is not None:
                bar.update(task, completed=update, info=info)
        done = max(start - 1, cfg.updates)
        if not (out / "last.pt").is_file():
            save_checkpoint(out / "last.pt", net, optimizer, cfg, done, None, extra())
        if not (out / "best.pt").is_file():  # no evaluation ran: the latest is the best we know
            save_checkpoint(out / "best.pt", net, optimizer, cfg, done, None, extra())
    finally:
        if bar is not None:
            bar.stop()
        pool.close()
        writer.close()
    return out / "best.pt"
