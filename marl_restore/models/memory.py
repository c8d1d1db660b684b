"""Per-crew memory carried across that crew's decisions (a GRU), or none (a feed-forward stand-in)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from . import rows

__all__ = ["CrewMemory", "MEMORIES"]

#: ``"gru"``: a recurrent state per crew; ``"none"``: a feed-forward layer of the same width (the ablation)
MEMORIES = ("gru", "none")


class CrewMemory(nn.Module):
    """A ``GRUCell(in_dim, hidden)`` stepped once per decision of a crew (``kind="gru"``), or, with
    ``kind="none"``, ``tanh(Linear(in_dim, hidden))`` of the current input only, which ignores the
    state: the same width and place in the network without any memory of past decisions.

    The caller keeps one state per crew (``initial_state(K)`` -> (K, hidden) zeros at episode
    start), passes the acting crew's row and stores the returned row back.

    Shapes: ``x`` (B, in_dim), ``h`` (B, hidden) -> (B, hidden).
    """

    def __init__(self, in_dim: int, hidden: int = 128, kind: str = "gru"):
        super().__init__()
        if kind not in MEMORIES:
            raise ValueError(f"memory must be one of {MEMORIES}, got {kind!r}")
        self.in_dim, self.hidden, self.kind = in_dim, hidden, kind
        if kind == "gru":
            self.cell = nn.GRUCell(in_dim, hidden)
        else:
            self.lin = nn.Linear(in_dim, hidden)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        (self.cell if self.kind == "gru" else self.lin).reset_parameters()

    def initial_state(self, n_crews: int, device=None) -> Tensor:
        return torch.zeros(n_crews, self.hidden, device=device)

    def forward(self, x: Tensor, h: Tensor) -> Tensor:
        if self.kind == "gru":
            return self.cell(x, h)
        return torch.tanh(self.lin(x))

    def step(self, x: Tensor, h: Tensor) -> Tensor:
        """:meth:`forward`, row-stable (:mod:`.rows`)."""
        if self.kind == "gru":
            return rows.gru_cell(self.cell, x, h)
        return torch.tanh(rows.linear(x, self.lin.weight, self.lin.bias))

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}({self.in_dim}, {self.hidden}, kind={self.kind!r})"
