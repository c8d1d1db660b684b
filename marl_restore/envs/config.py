"""Environment configuration: feeder, scenario sampling, reward weights and the simulator settings."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from ..grid.feeder import PROTECTION_SCHEMES
from ..hazards.families import MIXED_FAMILIES, check_family, check_split
from ..sim.config import SimConfig

__all__ = ["RewardWeights", "EnvConfig", "MIXED_FAMILIES"]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the team reward ``r = -a ENS - b travel - c idle - e viol + k crit_restored - q crit_out``.

    The first five terms are the paper's (eq. 6). ``q`` is an optional shaping term (0 by default,
    which is the paper's reward): a penalty per critical load per hour it is out. The paper's ``k``
    pays once per restoration, so it rewards restoring a critical load at all but, under hourly
    discounting, hardly rewards restoring it sooner; ``q`` charges every hour of a critical outage,
    which is what critical-load restoration time measures.

    Attributes:
        ens_per_mwh: ``a``, per MWh of energy not supplied.
        travel_per_km: ``b``, per km driven.
        idle_per_crew_h: ``c``, per crew-hour idle on shift.
        violation: ``e``, per masked action taken (only with ``illegal_action="hold"``).
        crit_restored: ``k``, per critical load restored.
        crit_out_per_h: ``q``, per critical load per hour without supply (critical-load hours).
    """

    ens_per_mwh: float = 1.0
    travel_per_km: float = 0.01
    idle_per_crew_h: float = 0.01
    violation: float = 10.0
    crit_restored: float = 1.0
    crit_out_per_h: float = 0.0

    def validate(self) -> "RewardWeights":
        """Every weight must be a finite number >= 0."""
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise ValueError(f"RewardWeights.{f.name} = {v!r}: must be a finite number >= 0")
        return self

    def reward(self, acc) -> float:
        return float(-self.ens_per_mwh * acc.ens_mwh - self.travel_per_km * acc.travel_km
                     - self.idle_per_crew_h * acc.idle_h - self.violation * acc.violations
                     + self.crit_restored * acc.crit_restored - self.crit_out_per_h * acc.crit_out_h)


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of the PettingZoo environment (validated by :meth:`validate`).

    Attributes:
        feeder: built-in feeder name or a feeder folder.
        family: scenario family, or ``"mixed"`` (hurricane, flood, combined, shifted in equal shares).
        split: seed split the scenarios of ``reset(seed=...)`` come from.
        reward: reward weights.
        sim: simulator settings: the crews (``sim.n_crews`` is the number of agents), work rules,
            replanning, limits, illegal-action handling (``SimConfig.preset("paper")`` for the
            paper's rules).
        protection: the feeder's devices: ``"sectionalizing"`` (published plus the added reclosers,
            fuses and load-break switches), ``"published"`` (the 0.2 model), or None (the feeder's
            ``protection`` setting).
    """

    feeder: str = "ieee13"
    family: str = "mixed"
    split: str = "train"
    reward: RewardWeights = field(default_factory=RewardWeights)
    sim: SimConfig = field(default_factory=SimConfig)
    protection: str | None = None

    @property
    def n_crews(self) -> int:
        """The number of crews (agents ``crew_0 .. crew_{K-1}``), from :attr:`sim`."""
        return self.sim.n_crews

    def validate(self) -> "EnvConfig":
        if not isinstance(self.feeder, str) or not self.feeder:
            raise ValueError(f"EnvConfig.feeder = {self.feeder!r}: give a built-in feeder name or a feeder folder")
        check_family("EnvConfig.family", self.family)
        check_split("EnvConfig.split", self.split)
        if not isinstance(self.reward, RewardWeights):
            raise ValueError(f"EnvConfig.reward = {self.reward!r}: must be a RewardWeights")
        if not isinstance(self.sim, SimConfig):
            raise ValueError(f"EnvConfig.sim = {self.sim!r}: must be a SimConfig")
        if self.protection is not None and self.protection not in PROTECTION_SCHEMES:
            raise ValueError(f"EnvConfig.protection = {self.protection!r}: choose one of {', '.join(PROTECTION_SCHEMES)}")
        self.reward.validate()
        self.sim.validate()
        return self
