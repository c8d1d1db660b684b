"""Environment configuration: feeder, crews, scenario sampling and reward weights."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..hazards.families import FAMILIES, SPLITS
from ..sim.config import SimConfig

__all__ = ["RewardWeights", "EnvConfig", "MIXED_FAMILIES"]

#: ``family="mixed"`` draws these in equal shares (the paper's mixed test set)
MIXED_FAMILIES = ("hurricane", "flood", "combined", "shifted")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the team reward ``r = -a ENS - b travel - c idle - e viol + k crit_restored``.

    Attributes:
        ens_per_mwh: ``a``, per MWh of energy not supplied.
        travel_per_km: ``b``, per km driven.
        idle_per_crew_h: ``c``, per crew-hour idle on shift.
        violation: ``e``, per masked action taken (only with ``illegal_action="hold"``).
        crit_restored: ``k``, per critical load restored.
    """

    ens_per_mwh: float = 1.0
    travel_per_km: float = 0.01
    idle_per_crew_h: float = 0.01
    violation: float = 10.0
    crit_restored: float = 1.0

    def reward(self, acc) -> float:
        return float(-self.ens_per_mwh * acc.ens_mwh - self.travel_per_km * acc.travel_km
                     - self.idle_per_crew_h * acc.idle_h - self.violation * acc.violations
                     + self.crit_restored * acc.crit_restored)


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of the PettingZoo environment (validated by :meth:`validate`).

    Attributes:
        feeder: built-in feeder name or a feeder folder.
        n_crews: number of crews K (agents ``crew_0 .. crew_{K-1}``).
        family: scenario family, or ``"mixed"`` (hurricane, flood, combined, shifted in equal shares).
        split: seed split the scenarios of ``reset(seed=...)`` come from.
        reward: reward weights.
        sim: simulator settings (work rules, replanning, limits, illegal-action handling);
            its ``n_crews`` is overridden by ``n_crews``.
    """

    feeder: str = "ieee13"
    n_crews: int = 3
    family: str = "mixed"
    split: str = "train"
    reward: RewardWeights = field(default_factory=RewardWeights)
    sim: SimConfig = field(default_factory=SimConfig)

    def validate(self) -> "EnvConfig":
        if self.family != "mixed" and self.family not in FAMILIES:
            raise ValueError(f"EnvConfig.family = {self.family!r}: choose 'mixed' or one of {', '.join(FAMILIES)}")
        if self.split not in SPLITS:
            raise ValueError(f"EnvConfig.split = {self.split!r}: choose one of {', '.join(SPLITS)}")
        if not isinstance(self.n_crews, int) or isinstance(self.n_crews, bool) or self.n_crews < 1:
            raise ValueError(f"EnvConfig.n_crews = {self.n_crews!r}: must be an integer >= 1")
        for name in ("ens_per_mwh", "travel_per_km", "idle_per_crew_h", "violation", "crit_restored"):
            v = getattr(self.reward, name)
            if not isinstance(v, (int, float)) or v < 0:
                raise ValueError(f"RewardWeights.{name} = {v!r}: must be a number >= 0")
        self.sim_config().validate()
        return self

    def sim_config(self) -> SimConfig:
        return replace(self.sim, n_crews=self.n_crews)
