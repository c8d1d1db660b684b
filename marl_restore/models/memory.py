"""Per-crew recurrent memory carried across that crew's decisions."""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["CrewMemory"]


class CrewMemory(nn.Module):
    """A ``GRUCell(in_dim, hidden)`` stepped once per decision of a crew.

    The caller keeps one state per crew (``initial_state(K)`` -> (K, hidden) zeros at episode
    start), passes the acting crew's row and stores the returned row back.

    Shapes: ``x`` (B, in_dim), ``h`` (B, hidden) -> (B, hidden).
    """

    def __init__(self, in_dim: int, hidden: int = 128):
        super().__init__()
        self.in_dim, self.hidden = in_dim, hidden
        self.cell = nn.GRUCell(in_dim, hidden)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        self.cell.reset_parameters()

    def initial_state(self, n_crews: int, device=None) -> Tensor:
        return torch.zeros(n_crews, self.hidden, device=device)

    def forward(self, x: Tensor, h: Tensor) -> Tensor:
        return self.cell(x, h)

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}({self.in_dim}, {self.hidden})"
