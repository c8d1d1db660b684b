"""Small PettingZoo wrappers around the AEC environment."""

from __future__ import annotations

from pettingzoo.utils.wrappers import BaseWrapper

__all__ = ["SeedOffset"]


class SeedOffset(BaseWrapper):
    """Shift every reset seed by ``offset`` (a reset without a seed uses ``offset`` itself).

    Runs a seed-driven test (PettingZoo's ``api_test`` resets with ``seed=0`` or none) on the
    scenario that ``reset(seed=offset)`` draws, e.g. to sweep conformance tests over many seeds.
    """

    def __init__(self, env, offset: int):
        super().__init__(env)
        self.offset = int(offset)

    def reset(self, seed=None, options=None):
        self.env.reset(seed=self.offset if seed is None else self.offset + int(seed), options=options)
