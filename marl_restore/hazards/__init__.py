"""Hazard surrogates and seeded storm scenarios."""
