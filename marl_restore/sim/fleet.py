"""The crew fleet of an episode: one record of each crew's type, skills, speed, depot and duty times.

Built once per simulator from :class:`~marl_restore.sim.SimConfig` (the dynamic state of the
crews lives in the simulator). Crew ``k`` is agent ``crew_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..grid.components import CLASS_TABLE
from .config import CREW_TYPES, SimConfig

__all__ = ["Fleet", "TYPE_NAMES"]

TYPE_NAMES = tuple(CREW_TYPES)


def _clearers(spec, can_repair: np.ndarray) -> np.ndarray:
    """Who clears trees off spans: the tree crews, or the line crews of a fleet without one."""
    tree = np.array([s.clear for s in spec], bool)
    return tree if tree.any() else can_repair.copy()


@dataclass(frozen=True, eq=False)
class Fleet:
    """Static facts of every crew (arrays over crews, shape (K,) unless noted).

    Attributes:
        type_index: index into :data:`TYPE_NAMES`.
        speed_kmph: open-road speed.
        can_repair / can_clear / can_patrol / can_switch / can_refuse: the type's skills
            (``paper``'s switching crews cannot repair).
        skills: (K, n_classes) repair skill per component class.
        depot: home depot index.
        arrival_h: when the crew is first available (mutual aid arrives later).
        first_shift_h: start of its first shift.
    """

    type_index: np.ndarray
    speed_kmph: np.ndarray
    can_repair: np.ndarray
    can_clear: np.ndarray
    can_patrol: np.ndarray
    can_switch: np.ndarray
    can_refuse: np.ndarray
    skills: np.ndarray
    depot: np.ndarray
    arrival_h: np.ndarray
    first_shift_h: np.ndarray

    @property
    def K(self) -> int:
        return len(self.type_index)

    def type_name(self, k: int) -> str:
        return TYPE_NAMES[int(self.type_index[k])]

    @classmethod
    def build(cls, cfg: SimConfig, n_depots: int) -> "Fleet":
        K = cfg.n_crews
        types = cfg.crew_types()
        spec = [CREW_TYPES[t] for t in types]
        can_repair = np.array([s.repair for s in spec], bool)
        if cfg.n_switching_crews:  # the paper's optional switching crews: the last ones only switch
            can_repair[K - cfg.n_switching_crews:] = False
        skills = np.repeat(can_repair[:, None], len(CLASS_TABLE), axis=1)
        return cls(
            type_index=np.array([TYPE_NAMES.index(t) for t in types], np.int64),
            speed_kmph=np.array([cfg.crew_speed_kmph * s.speed_factor for s in spec], float),
            can_repair=can_repair,
            can_clear=_clearers(spec, can_repair) & cfg.tree_work,
            can_patrol=np.array([s.patrol for s in spec], bool) & cfg.patrols,
            can_switch=np.array([s.switch for s in spec], bool),
            can_refuse=np.array([s.refuse for s in spec], bool) & cfg.fuse_latch,
            skills=skills,
            depot=np.arange(K) % max(n_depots, 1),
            arrival_h=np.array(cfg.arrival_h(), float),
            first_shift_h=np.array(cfg.first_shift_h(), float),
        )
