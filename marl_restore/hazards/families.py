"""Scenario families and seed splits.

A family is a set of ranges from which one storm's hazard parameters are drawn:

* ``hurricane``: Saffir-Simpson Cat 2-4 landfalls (wind only).
* ``flood``: a riverine/pluvial flood: baseline channel plus a GP perturbation (no wind).
* ``combined``: a Cat 2-4 hurricane with its rain flood.
* ``shifted``: outside the training range: Cat 5, long damage correlation length, deeper
  and more persistent flooding and heavy access loss. Use it to test generalisation.

Category pressures follow the Saffir-Simpson table of Landsea/AOML with p_env = 1013 hPa;
radius and profile relations are those of parameters.md section 4.

Seed splits are disjoint ranges (``SPLITS``): train ``[0, 1e6)``, validation ``[1e6, 1e6+1e4)``,
test ``[2e6, 2e6+1e4)``. ``split_seeds("test", 300)`` gives the first 300 test seeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FAMILIES", "FamilySpec", "family_spec", "SPLITS", "split_seeds", "CATEGORY_DP_HPA", "MIXED_FAMILIES",
           "mixed_family", "check_family", "check_split"]

#: central pressure deficit range (hPa) per Saffir-Simpson category, p_env = 1013 hPa
CATEGORY_DP_HPA = {2: (34.0, 48.0), 3: (49.0, 68.0), 4: (69.0, 93.0), 5: (94.0, 115.0)}


@dataclass(frozen=True)
class FamilySpec:
    """Parameter ranges of one family (all uniform unless stated).

    Attributes:
        wind: whether the family has a hurricane wind field.
        flood: whether it has a flood depth field.
        categories: Saffir-Simpson categories drawn uniformly.
        offset_rm: range of the track's closest approach to the territory centre, in R_m
            (either side of the track, drawn with equal odds).
        speed_mps: storm translation speed range (parameters.md: 5 m/s default, 2-10 range).
        land_factor: marine-to-land reduction of the surface wind (suburban roughness; A).
        flood_peak_m: peak baseline depth in the flood channel.
        freeboard_m: height of dry land above the flood level away from the channel: the
            baseline is ``peak * exp(-d^2 / 2 w^2) - freeboard`` (negative = dry).
        flood_width_km: channel half-width (Gaussian valley sigma).
        flood_sigma_m: GP standard deviation of the depth perturbation.
        flood_ell_km: GP correlation length.
        copula_ell_km: correlation length of the damage copula.
        road_q_scale: multiplier on the wind (tree-fall) road closure probability only (access
            loss); flood closure is physical and not scaled. The per-km tree closure curves of
            parameters.md section 5 (assumed) close about half of the 0.75-1 km segments in a Cat
            2-4 storm; 0.35 calibrates that to about a fifth.
        rho0: travel-time inflation at t=0 (eases to 1 by ``rho_end_h``).
        rho_end_h: time by which debris inflation is gone.
        recession_h: flood recession time constant (roads reopen as depth falls).
        discovery_theta_h: scale of the Gamma(k=2) post-eye surge of ticket confirmations.
            parameters.md section 6 gives 12 h for utility-wide events (full assessment in
            24-48 h when restoration takes 10+ days); a single ~900-customer feeder with ~12 km
            of line is patrolled faster, so 6 h (mean 12 h, ~95 % known by ~30 h with the
            night slowdown) is the default (A). ``shifted`` keeps the slow 12 h.
    """

    name: str
    wind: bool
    flood: bool
    categories: tuple[int, ...] = (2, 3, 4)
    offset_rm: tuple[float, float] = (0.0, 2.0)
    speed_mps: tuple[float, float] = (3.0, 8.0)
    land_factor: float = 0.8
    flood_peak_m: tuple[float, float] = (0.6, 1.8)
    freeboard_m: float = 0.5
    flood_width_km: tuple[float, float] = (0.6, 1.5)
    flood_sigma_m: tuple[float, float] = (0.2, 0.4)
    flood_ell_km: tuple[float, float] = (0.8, 2.0)
    copula_ell_km: tuple[float, float] = (0.5, 1.5)
    road_q_scale: float = 0.35
    rho0: tuple[float, float] = (1.2, 1.8)
    rho_end_h: tuple[float, float] = (72.0, 120.0)
    recession_h: tuple[float, float] = (12.0, 36.0)
    discovery_theta_h: float = 6.0


FAMILIES: dict[str, FamilySpec] = {
    "hurricane": FamilySpec("hurricane", wind=True, flood=False),
    "flood": FamilySpec("flood", wind=False, flood=True),
    "combined": FamilySpec("combined", wind=True, flood=True, flood_peak_m=(0.4, 1.4)),
    "shifted": FamilySpec("shifted", wind=True, flood=True, categories=(5,), offset_rm=(1.5, 3.0),
                          flood_peak_m=(1.2, 2.5), flood_ell_km=(2.5, 5.0), copula_ell_km=(3.0, 6.0),
                          road_q_scale=0.6, rho0=(1.8, 2.0), rho_end_h=(120.0, 168.0), recession_h=(36.0, 72.0),
                          discovery_theta_h=12.0),
}

SPLITS: dict[str, tuple[int, int]] = {
    "train": (0, 1_000_000),
    "validation": (1_000_000, 1_010_000),
    "test": (2_000_000, 2_010_000),
}


def family_spec(name: str) -> FamilySpec:
    try:
        return FAMILIES[name]
    except KeyError:
        raise ValueError(f"unknown scenario family {name!r}; choose one of {', '.join(FAMILIES)}") from None


def split_seeds(split: str, n: int, start: int = 0) -> np.ndarray:
    """The first ``n`` seeds (after ``start``) of a split ("train", "validation", "test")."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    lo, hi = SPLITS[split]
    if n < 0 or start < 0 or lo + start + n > hi:
        raise ValueError(f"split {split!r} holds {hi - lo} seeds; asked for {n} from offset {start}")
    return np.arange(lo + start, lo + start + n, dtype=np.int64)


#: ``family="mixed"`` means these in equal shares (the paper's mixed test set)
MIXED_FAMILIES = ("hurricane", "flood", "combined", "shifted")


def mixed_family(family: str, i: int) -> str:
    """The family of the ``i``-th scenario of a list: ``family`` itself, or for ``"mixed"`` the
    ``i``-th of :data:`MIXED_FAMILIES`, cycling (so the families come in equal shares)."""
    return MIXED_FAMILIES[int(i) % len(MIXED_FAMILIES)] if family == "mixed" else family


def check_family(owner: str, family, mixed: bool = True) -> None:
    """Raise ``ValueError`` naming ``owner`` (e.g. ``"EnvConfig.family"``) unless ``family`` is valid."""
    ok = (mixed and family == "mixed") or (isinstance(family, str) and family in FAMILIES)
    if not ok:
        choices = ("'mixed' or one of " if mixed else "one of ") + ", ".join(FAMILIES)
        raise ValueError(f"{owner} = {family!r}: choose {choices}")


def check_split(owner: str, split) -> None:
    """Raise ``ValueError`` naming ``owner`` unless ``split`` is a seed split."""
    if not (isinstance(split, str) and split in SPLITS):
        raise ValueError(f"{owner} = {split!r}: choose one of {', '.join(SPLITS)}")
