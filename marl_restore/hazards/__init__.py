"""Hazard surrogates (section II of the paper) and seeded storm scenarios.

Layer: above ``grid`` (it places hazards on a feeder's assets), below ``sim``.
"""

from .families import FAMILIES, MIXED_FAMILIES, SPLITS, FamilySpec, check_family, check_split, family_spec, mixed_family, split_seeds
from .handbuilt import handbuilt_scenario
from .scenario import DEFAULT_HORIZON_H, DEFAULT_SHIFT_H, HazardParams, Scenario, sample_scenario

__all__ = ["DEFAULT_HORIZON_H", "DEFAULT_SHIFT_H", "FAMILIES", "MIXED_FAMILIES", "SPLITS", "FamilySpec", "HazardParams", "Scenario", "check_family",
           "check_split", "family_spec", "handbuilt_scenario", "mixed_family", "sample_scenario", "split_seeds"]
