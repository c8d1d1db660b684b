"""Training configuration (one frozen dataclass, validated by :meth:`TrainConfig.validate`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from ..envs.config import EnvConfig, RewardWeights
from ..hazards.families import check_family
from ..policies.heuristics import EXPERTS as HEURISTIC_EXPERTS
from ..sim.config import MAX_CREWS, SimConfig
from ..workers import check_backend

#: the network variants (the values of :class:`~marl_restore.models.RestorationPolicyNet`'s ``encoder``,
#: ``memory`` and ``critic``; listed here so that validating a config does not load torch)
ENCODERS = ("gnn", "mlp")
MEMORIES = ("gru", "none")
CRITICS = ("central", "local")

__all__ = ["TrainConfig", "EXPERTS", "parse_expert"]

#: the policies behaviour cloning can imitate by name: the heuristics, the rolling MILP, the hindsight
#: incumbents and the shipped learned policies (``mappo``: the feeder's own checkpoint, else ``multi.pt``;
#: ``imitation``: the shipped MILP clones). A checkpoint path (``*.pt``) is an expert too.
EXPERTS = HEURISTIC_EXPERTS + ("milp", "hindsight", "hindsight-milp", "mappo", "imitation")


def parse_expert(spec: str) -> dict:
    """``--expert`` as ``{feeder or None: expert}``: comma-separated entries, each ``FEEDER=EXPERT``
    (that training feeder's expert) or a bare ``EXPERT`` (the expert of every other feeder, key None).
    An expert is a name in :data:`EXPERTS` or a checkpoint path ending in ``.pt``. An entry splits at
    its first ``=``, so a checkpoint path may hold ``=`` after a feeder (``ieee13=runs/lr=3e-4/last.pt``);
    an entry that is itself an existing checkpoint file is a default expert whatever it holds. Paths
    cannot hold commas. Raises ValueError (without the ``TrainConfig`` prefix) on a malformed spec."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError("must be an expert name, a checkpoint path or FEEDER=EXPERT entries")
    out: dict = {}
    for entry in (e.strip() for e in spec.split(",")):
        whole = "=" not in entry or (entry.endswith(".pt") and Path(entry).is_file())
        feeder, sep, name = ("", "", entry) if whole else entry.partition("=")
        feeder, name = feeder.strip() or None, name.strip()
        if not name or (sep and feeder is None):
            raise ValueError(f"entry {entry!r} is empty: write EXPERT or FEEDER=EXPERT")
        if feeder in out:
            raise ValueError(f"{'the default expert' if feeder is None else repr(feeder)} is given twice")
        if name not in EXPERTS and not name.endswith(".pt"):
            raise ValueError(f"{name!r} is not an expert: choose one of {', '.join(EXPERTS)}, or a checkpoint *.pt")
        out[feeder] = name
    return out


@dataclass(frozen=True)
class TrainConfig:
    """MAPPO training settings.

    Attributes:
        feeders: feeders to train on (built-in names or feeder folders); several = mixed-feeder training.
        crews: crew counts K sampled per episode, e.g. ``(3, 4, 5, 6, 7, 8, 9)``.
        family: scenario family, or ``"mixed"`` (hurricane, flood, combined, shifted in equal shares).
            Each episode task carries its own family, passed to the environment at reset;
            :meth:`env_config` therefore builds a ``"mixed"`` environment whatever this field says,
            and this field (through the task lists) decides what is trained and validated on.
        updates: PPO updates (each: collect, then ``epochs`` passes over the batch).
        episodes_per_update: episodes collected per update.
        workers: rollout worker processes (0: collect in the learner process).
        rollout_envs: environments each worker plays in lockstep, with one batched network forward
            over their pending decisions (results do not depend on it, only the speed and memory).
        lr: Adam learning rate.
        gamma: discount per simulated hour (the decision-to-decision discount is ``gamma ** dt_h``).
        gae_lambda: GAE lambda.
        clip: PPO ratio clip epsilon.
        value_clip: clip of the (normalised) value change; 0 disables value clipping.
        entropy_coef_start: entropy bonus at the first update.
        entropy_coef_end: entropy bonus at the last update (linear schedule in between).
        value_coef: weight of the value loss.
        max_grad_norm: global gradient-norm clip.
        epochs: passes over each batch.
        minibatch_size: decisions per minibatch (rounded to whole chunks).
        chunk_len: recurrent chunk length: consecutive decisions of one crew, GRU re-run from the
            stored state at the chunk start.
        hidden: encoder / MLP width of :class:`~marl_restore.models.RestorationPolicyNet`.
        layers: message-passing rounds.
        conv: ``"sage"`` or ``"gatv2"``.
        gru_hidden: GRU state size.
        encoder: ``"gnn"`` (message passing over the feeder and road graphs) or ``"mlp"`` (the
            ablation: each node embedded from its own features only).
        memory: ``"gru"`` (per-crew recurrent memory) or ``"none"`` (a feed-forward layer instead).
        critic: ``"central"`` (MAPPO: the critic pools the whole decision graph) or ``"local"``
            (IPPO: the critic sees what the acting crew's actor reads, its own embedding, memory and
            the global features).
        reward: team reward weights of the environment.
        reward_scale: rewards are multiplied by this before GAE (keeps returns about O(1)).
        eval_every: evaluate greedily on the validation seeds every this many updates (0: never,
            then the best checkpoint is the last one).
        eval_scenarios: number of validation seeds (split ``"validation"``) per (feeder, K) evaluated.
        eval_crews: crew counts evaluated (empty: the smallest, median and largest of ``crews``).
        seed: seeds torch and the scenario sampler.
        horizon_h: episode horizon in hours.
        curriculum: for the first half of the updates train on the first family only (hurricane
            when ``family="mixed"``) and the smaller half of ``crews``, then on everything.
        bc_warmstart_updates: behaviour-cloning iterations from the ``expert`` heuristic
            before PPO (each collects ``episodes_per_update`` expert episodes and fits
            ``epochs`` passes of cross-entropy plus the value loss); 0 disables.
        temperature: softmax temperature of the behaviour policy during rollouts.
        expert: the policy imitated by the warm start (and logged as the expert action):
            ``switch-greedy`` (default), ``greedy-value``, ``travel-aware``, ``milp`` (the rolling
            MILP at its default 1 s cap: it labels every decision the rollouts reach),
            ``hindsight`` (the hindsight incumbent, a privileged expert: it is given each episode's
            true scenario, as in evaluation, and labels with its plan what the learner sees only
            through observations), ``hindsight-milp`` (the same, comparing the rolling MILP as
            well: never worse than the MILP on any storm), a trained policy (a checkpoint path
            ``*.pt``, its greedy actions; ``mappo``: the shipped policy of each feeder, else
            ``multi.pt``; ``imitation``: the shipped MILP clones), or one expert per training feeder
            (policy distillation): ``"ieee13=a.pt,b.pt"`` is ``a.pt`` on ieee13 and ``b.pt`` on the
            other feeders (see :func:`parse_expert`, :meth:`expert_for`).
        soft_labels: 0 (default): behaviour cloning fits the expert's action (cross-entropy of a
            hard label). ``T > 0``: it fits the expert's whole action distribution at softmax
            temperature ``T`` (policy distillation with soft targets, the cross-entropy
            ``-sum_a p_expert(a) log p_learner(a)``): a trained expert (a checkpoint, ``mappo``,
            ``imitation``) gives its masked softmax of ``logits / T``, any other expert a one-hot
            of its action (so its loss is the hard one). The label (and the accuracy) stay the
            expert's action.
        bc_aggregate: behaviour cloning fits the datasets of the last this many iterations together
            (DAgger's aggregation; 1: the current one only). Every iteration's labelled decisions
            are written to ``bc_data/iter_NNN.npz`` in the run folder and read back from there.
        dagger: behaviour-cloning iterations after the first (all of them when starting from
            ``--init-from`` weights) let the learner act, sampling at ``temperature``, and fit the
            expert's action in the states the learner reaches (DAgger), which removes the
            compounding error of cloning on the expert's states only.
        torch_threads: torch intra-op threads of the learner process (rollout workers use one).
        device: where the learner runs its minibatches: ``"cpu"`` (default, the tested path) or
            ``"cuda"`` / ``"cuda:N"`` when a GPU is present (rollouts stay on the CPU).
        backend: where the rollouts run: ``"local"`` (``workers`` spawned processes) or ``"ray"``
            (one Ray actor per CPU of the cluster, the weights broadcast through Ray's object
            store once per update; needs the ``ray`` extra). The results do not depend on it.
        address: with ``backend="ray"``, the cluster to join (``"auto"``, ``"ray://host:port"``,
            ``"host:port"``); None: a local Ray with ``workers`` CPUs.
    """

    feeders: tuple[str, ...] = (EnvConfig.feeder,)
    crews: tuple[int, ...] = (3, 4, 5, 6, 7, 8, 9)
    family: str = EnvConfig.family
    updates: int = 100
    episodes_per_update: int = 8
    workers: int = 2
    rollout_envs: int = 8
    lr: float = 3e-4
    gamma: float = 0.98
    gae_lambda: float = 0.95
    clip: float = 0.2
    value_clip: float = 0.2
    entropy_coef_start: float = 0.01
    entropy_coef_end: float = 0.001
    value_coef: float = 0.5
    max_grad_norm: float = 0.5
    epochs: int = 4
    minibatch_size: int = 256
    chunk_len: int = 4
    hidden: int = 64
    layers: int = 2
    conv: str = "sage"
    gru_hidden: int = 128
    encoder: str = "gnn"
    memory: str = "gru"
    critic: str = "central"
    reward: RewardWeights = field(default_factory=RewardWeights)
    reward_scale: float = 0.1
    eval_every: int = 10
    eval_scenarios: int = 8
    eval_crews: tuple[int, ...] = ()
    seed: int = 0
    horizon_h: float = SimConfig.horizon_h
    curriculum: bool = False
    bc_warmstart_updates: int = 0
    temperature: float = 1.0
    expert: str = "switch-greedy"
    dagger: bool = False
    bc_aggregate: int = 1
    soft_labels: float = 0.0
    torch_threads: int = 1
    device: str = "cpu"
    backend: str = "local"
    address: str | None = None

    # ------------------------------------------------------------------ checks
    def validate(self) -> "TrainConfig":
        def bad(name, why):
            raise ValueError(f"TrainConfig.{name} = {getattr(self, name)!r}: {why}")

        def is_int(v):
            return isinstance(v, int) and not isinstance(v, bool)

        if not isinstance(self.feeders, tuple) or not self.feeders or not all(isinstance(f, str) and f for f in self.feeders):
            bad("feeders", "must be a non-empty tuple of feeder names or folders, e.g. ('ieee13',)")
        if not isinstance(self.crews, tuple) or not self.crews or not all(is_int(k) and 1 <= k <= MAX_CREWS
                                                                          for k in self.crews):
            bad("crews", f"must be a non-empty tuple of integers in [1, {MAX_CREWS}], e.g. (3, 4, 5)")
        if not isinstance(self.eval_crews, tuple) or not all(is_int(k) and k >= 1 for k in self.eval_crews):
            bad("eval_crews", "must be a tuple of integers >= 1 (empty: derived from crews)")
        check_family("TrainConfig.family", self.family)
        for name in ("episodes_per_update", "rollout_envs", "epochs", "minibatch_size", "chunk_len", "hidden", "layers",
                     "gru_hidden", "bc_aggregate"):
            if not is_int(getattr(self, name)) or getattr(self, name) < 1:
                bad(name, "must be an integer >= 1")
        if not is_int(self.updates) or self.updates < (0 if self.bc_warmstart_updates else 1):
            bad("updates", "must be an integer >= 1 (>= 0 with behaviour cloning: bc_warmstart_updates >= 1)")
        if not is_int(self.torch_threads) or not 1 <= self.torch_threads <= 256:
            bad("torch_threads", "must be an integer in [1, 256]")
        for name in ("workers", "eval_every", "eval_scenarios", "bc_warmstart_updates", "seed"):
            if not is_int(getattr(self, name)) or getattr(self, name) < 0:
                bad(name, "must be an integer >= 0")
        for name in ("lr", "max_grad_norm", "horizon_h", "reward_scale", "temperature"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
                bad(name, "must be a positive number")
        v = self.soft_labels
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not 0 <= v < float("inf"):
            bad("soft_labels", "must be 0 (hard labels) or a positive softmax temperature")
        for name in ("gamma", "gae_lambda"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not 0 < v <= 1:
                bad(name, "must be in (0, 1]")
        for name in ("clip", "value_clip", "entropy_coef_start", "entropy_coef_end", "value_coef"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
                bad(name, "must be a number >= 0")
        if self.clip <= 0:
            bad("clip", "must be > 0")
        if not isinstance(self.device, str) or not (self.device == "cpu" or self.device == "cuda"
                                                    or (self.device.startswith("cuda:") and self.device[5:].isdigit())):
            bad("device", "must be 'cpu', 'cuda' or 'cuda:N'")
        check_backend(self.backend, self.address, "TrainConfig.backend =", "TrainConfig.address =")
        if self.backend == "ray" and self.address is None and self.workers < 1:
            bad("workers", "must be >= 1 with backend 'ray' (the CPUs of the local Ray)")
        if not isinstance(self.dagger, bool):
            bad("dagger", "must be True or False")
        try:
            experts = parse_expert(self.expert)
        except ValueError as e:
            bad("expert", str(e))
        for f in experts:
            if f is not None and f not in self.feeders:
                bad("expert", f"{f!r} is not a training feeder (feeders: {', '.join(self.feeders)})")
        if None not in experts and set(self.feeders) - set(experts):
            bad("expert", f"no expert for feeder(s) {', '.join(sorted(set(self.feeders) - set(experts)))}: "
                          "add FEEDER=EXPERT entries or a default EXPERT")
        for name in set(experts.values()):
            if name.endswith(".pt") and not Path(name).is_file():
                bad("expert", f"checkpoint {name} does not exist")
        if self.conv not in ("sage", "gatv2"):
            bad("conv", "choose 'sage' or 'gatv2'")
        for name, allowed in (("encoder", ENCODERS), ("memory", MEMORIES), ("critic", CRITICS)):
            if getattr(self, name) not in allowed:
                bad(name, f"choose one of {', '.join(allowed)}")
        if not isinstance(self.reward, RewardWeights):
            bad("reward", "must be a marl_restore.envs.config.RewardWeights")
        self.reward.validate()
        self.env_config(self.feeders[0], self.crews[0]).sim.validate()
        if self.minibatch_size < self.chunk_len:
            bad("minibatch_size", f"must be >= chunk_len ({self.chunk_len})")
        return self

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict:
        """Plain builtins (JSON- and ``torch.load(weights_only=True)``-safe)."""
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"TrainConfig: unknown field(s) {', '.join(unknown)}")
        kw = dict(d)
        for k in ("feeders", "crews", "eval_crews"):
            if k in kw:
                kw[k] = tuple(kw[k])
        if isinstance(kw.get("reward"), dict):
            kw["reward"] = RewardWeights(**kw["reward"])
        return cls(**kw)

    def env_config(self, feeder: str, n_crews: int) -> EnvConfig:
        """The environment of a training or validation episode on ``feeder`` with ``n_crews`` crews."""
        return EnvConfig(feeder=feeder, family="mixed", split="train", reward=self.reward,
                         sim=replace(SimConfig(), n_crews=int(n_crews), horizon_h=float(self.horizon_h)))

    def expert_for(self, feeder: str) -> str:
        """The expert of training feeder ``feeder`` (a name in :data:`EXPERTS` or a checkpoint path)."""
        experts = parse_expert(self.expert)
        return experts.get(feeder, experts.get(None))

    def resolved_eval_crews(self) -> tuple[int, ...]:
        if self.eval_crews:
            return self.eval_crews
        ks = sorted(self.crews)
        return tuple(sorted({ks[0], ks[len(ks) // 2], ks[-1]}))

    def model_kwargs(self) -> dict:
        """The :class:`~marl_restore.models.RestorationPolicyNet` arguments of this config."""
        return {"hidden": self.hidden, "layers": self.layers, "conv": self.conv, "gru_hidden": self.gru_hidden,
                "encoder": self.encoder, "memory": self.memory, "critic": self.critic}

    def entropy_coef(self, update: int) -> float:
        """Linear schedule from ``entropy_coef_start`` (update 1) to ``entropy_coef_end`` (last)."""
        frac = 0.0 if self.updates <= 1 else (update - 1) / (self.updates - 1)
        frac = min(max(frac, 0.0), 1.0)
        return self.entropy_coef_start + frac * (self.entropy_coef_end - self.entropy_coef_start)
