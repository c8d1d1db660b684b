"""The configuration of one evaluation run (:class:`EvalConfig`) and its scenario list."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

from ..envs.config import EnvConfig
from ..grid.loader import builtin_feeders
from ..hazards.families import SPLITS, check_family, check_split, mixed_family, split_seeds
from ..policies import available_policies
from ..sim.config import MAX_CREWS, PRESETS, SimConfig
from ..workers import check_backend

__all__ = ["EvalConfig", "scenario_list", "MAX_SCENARIOS"]

#: the largest scenario list one run may ask for (every split holds fewer seeds than this)
MAX_SCENARIOS = 100_000


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation run: every method on the same scenarios.

    Attributes:
        feeder: built-in feeder name (``ieee13``, ``ieee123``) or a feeder folder.
        n_crews: number of crews K.
        methods: policy names (see :func:`marl_restore.policies.available_policies`).
        family: a scenario family, or ``"mixed"`` (hurricane, flood, combined, shifted in equal shares).
        n_scenarios: number of scenarios: the first ``n_scenarios`` seeds of ``split`` after ``seed_offset``.
        split: seed split (train, validation, test).
        workers: worker processes (1 runs in-process); with the ``ray`` backend, the CPUs of the
            local Ray it starts (a running Ray, or one at ``address``, brings its own CPUs).
        horizon_h: episode horizon in hours.
        seed_offset: index of the first seed within the split.
        record_dir: when set, one replay file per episode is written there.
        policy_options: per-method constructor arguments, e.g. ``{"mappo": {"checkpoint": "best.pt"}}``.
        torch_threads: torch intra-op threads per worker (learned policies; small graphs want 1).
        preset: the simulator's rules, ``"v2"`` (default) or ``"paper"`` (:meth:`SimConfig.preset`).
        fleet: crew types and counts, e.g. ``(("line", 4), ("tree", 1), ("assess", 1))`` (their sum is
            ``n_crews``); empty: the preset's mix for ``n_crews``.
        protection: the feeder's devices, ``"sectionalizing"`` or ``"published"``; None: the
            feeder's own setting.
        limit_rule: :attr:`SimConfig.limit_rule` (``"no-worse"`` or ``"strict"``); None: the preset's.
        batch_envs: episodes each worker plays at once in lockstep; a learned policy acts on all
            their pending decisions in one batched forward. The results do not depend on it (only
            the speed and memory do).
        backend: where the tasks run: ``"local"`` (worker processes on this machine) or ``"ray"``
            (Ray tasks, on a local Ray or the cluster at ``address``; needs the ``ray`` extra). The
            results do not depend on it.
        address: with ``backend="ray"``, the cluster to join: ``"auto"`` (the one this node
            belongs to), ``"ray://host:port"`` (Ray Client) or ``"host:port"``; None: a local Ray.
    """

    feeder: str = EnvConfig.feeder
    n_crews: int = 6
    methods: tuple[str, ...] = ("greedy-value", "travel-aware", "random")
    family: str = EnvConfig.family
    n_scenarios: int = 300
    split: str = "test"
    workers: int = 2
    horizon_h: float = SimConfig.horizon_h
    seed_offset: int = 0
    record_dir: str | None = None
    policy_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    torch_threads: int = 1
    preset: str = "v2"
    fleet: tuple[tuple[str, int], ...] = ()
    protection: str | None = None
    limit_rule: str | None = None
    batch_envs: int = 8
    backend: str = "local"
    address: str | None = None

    def __post_init__(self):
        if isinstance(self.methods, str):
            object.__setattr__(self, "methods", (self.methods,))
        elif isinstance(self.methods, list):
            object.__setattr__(self, "methods", tuple(self.methods))
        if isinstance(self.record_dir, Path):
            object.__setattr__(self, "record_dir", str(self.record_dir))

    def validate(self) -> "EvalConfig":
        """Check every field; raise ``ValueError`` naming the first bad one."""
        if not isinstance(self.feeder, str) or not (self.feeder in builtin_feeders() or Path(self.feeder).is_dir()):
            raise ValueError(f"EvalConfig.feeder = {self.feeder!r}: choose one of {', '.join(builtin_feeders())} "
                             f"or an existing feeder folder")
        if not _is_int(self.n_crews) or not 1 <= self.n_crews <= MAX_CREWS:
            raise ValueError(f"EvalConfig.n_crews = {self.n_crews!r}: must be an integer in [1, {MAX_CREWS}]")
        if not isinstance(self.methods, tuple) or not self.methods:
            raise ValueError(f"EvalConfig.methods = {self.methods!r}: give at least one method; "
                             f"available: {', '.join(available_policies())}")
        for m in self.methods:
            if m not in available_policies():
                raise ValueError(f"EvalConfig.methods: unknown method {m!r}; available: "
                                 f"{', '.join(available_policies())}")
        if len(set(self.methods)) != len(self.methods):
            raise ValueError(f"EvalConfig.methods = {self.methods!r}: a method is listed twice")
        check_family("EvalConfig.family", self.family)
        check_split("EvalConfig.split", self.split)
        if not _is_int(self.n_scenarios) or not 1 <= self.n_scenarios <= MAX_SCENARIOS:
            raise ValueError(f"EvalConfig.n_scenarios = {self.n_scenarios!r}: must be an integer in "
                             f"[1, {MAX_SCENARIOS}]")
        if not _is_int(self.seed_offset) or self.seed_offset < 0:
            raise ValueError(f"EvalConfig.seed_offset = {self.seed_offset!r}: must be an integer >= 0")
        lo, hi = SPLITS[self.split]
        if self.seed_offset + self.n_scenarios > hi - lo:
            raise ValueError(f"EvalConfig.n_scenarios = {self.n_scenarios}: split {self.split!r} holds {hi - lo} "
                             f"seeds, asked for {self.n_scenarios} from offset {self.seed_offset}")
        if not _is_int(self.workers) or self.workers < 1:
            raise ValueError(f"EvalConfig.workers = {self.workers!r}: must be an integer >= 1")
        if not _is_int(self.torch_threads) or self.torch_threads < 1:
            raise ValueError(f"EvalConfig.torch_threads = {self.torch_threads!r}: must be an integer >= 1")
        if not _is_int(self.batch_envs) or not 1 <= self.batch_envs <= 256:
            raise ValueError(f"EvalConfig.batch_envs = {self.batch_envs!r}: must be an integer in [1, 256]")
        if (not isinstance(self.horizon_h, (int, float)) or isinstance(self.horizon_h, bool)
                or not math.isfinite(self.horizon_h) or self.horizon_h <= 0):
            raise ValueError(f"EvalConfig.horizon_h = {self.horizon_h!r}: must be a finite number > 0")
        if self.record_dir is not None and not isinstance(self.record_dir, str):
            raise ValueError(f"EvalConfig.record_dir = {self.record_dir!r}: must be a folder path or None")
        if not isinstance(self.policy_options, Mapping):
            raise ValueError(f"EvalConfig.policy_options = {self.policy_options!r}: must map method -> options")
        for m, opts in self.policy_options.items():
            if m not in self.methods:
                raise ValueError(f"EvalConfig.policy_options: options for {m!r}, which is not among the methods "
                                 f"({', '.join(self.methods)})")
            if not isinstance(opts, Mapping) or not all(isinstance(k, str) for k in opts):
                raise ValueError(f"EvalConfig.policy_options[{m!r}] = {opts!r}: must map argument name -> value")
        if self.limit_rule is not None and self.limit_rule not in ("no-worse", "strict"):
            raise ValueError(f"EvalConfig.limit_rule = {self.limit_rule!r}: choose no-worse or strict (or None)")
        if self.preset not in PRESETS:
            raise ValueError(f"EvalConfig.preset = {self.preset!r}: choose one of {', '.join(PRESETS)}")
        check_backend(self.backend, self.address, "EvalConfig.backend =", "EvalConfig.address =")
        self.env_config().validate()
        return self

    def env_config(self) -> EnvConfig:
        """The environment every method runs in."""
        sim = SimConfig.preset(self.preset, n_crews=self.n_crews, horizon_h=float(self.horizon_h),
                               **({"fleet": tuple(tuple(x) for x in self.fleet)} if self.fleet else {}),
                               **({"limit_rule": self.limit_rule} if self.limit_rule is not None else {}))
        return EnvConfig(feeder=self.feeder, family=self.family, split=self.split, sim=sim,
                         protection=self.protection)

    def options_for(self, method: str) -> dict:
        """Constructor arguments of ``method`` (from :attr:`policy_options`)."""
        return dict(self.policy_options.get(method, {}))


def scenario_list(cfg: EvalConfig) -> list[tuple[int, str]]:
    """The ``(seed, family)`` pairs of an evaluation, in order.

    The first ``n_scenarios`` seeds of the split (after ``seed_offset``); with ``family="mixed"``
    the ``i``-th seed gets the ``i``-th mixed family (:func:`~marl_restore.hazards.mixed_family`),
    so the families come in equal shares (75 each of the 300 test scenarios).
    """
    seeds = split_seeds(cfg.split, cfg.n_scenarios, start=cfg.seed_offset)
    return [(int(s), mixed_family(cfg.family, i)) for i, s in enumerate(seeds)]
