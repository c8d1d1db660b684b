"""Hazard surrogates (section II of the paper) and seeded storm scenarios."""

from .families import FAMILIES, SPLITS, FamilySpec, family_spec, split_seeds
from .scenario import HazardParams, Scenario, sample_scenario

__all__ = ["FAMILIES", "SPLITS", "FamilySpec", "HazardParams", "Scenario", "family_spec", "sample_scenario",
           "split_seeds"]
