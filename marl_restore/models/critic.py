"""Centralized, agent-specific critic."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch_geometric.nn import global_mean_pool

from . import rows
from .graph import GLOBAL_DIM

__all__ = ["CentralCritic"]

POOLED_TYPES = ("bus", "component", "road", "crew")


class CentralCritic(nn.Module):
    r"""Value of the acting crew's decision.

    Input: the mean embedding of each node type (bus, component, road, crew; 4H), the global
    features (11), the acting crew's embedding (H) and its GRU state (G) -> MLP -> scalar.

    Shapes: ``emb`` {t: (N_t, H)}, ``batch`` {t: (N_t,)}, ``global_x`` (B, 11), ``crew_self``
    (B, H), ``h`` (B, G) -> (B,).
    """

    def __init__(self, hidden: int = 64, gru_hidden: int = 128, mlp_hidden: int | None = None):
        super().__init__()
        mlp_hidden = mlp_hidden or 2 * hidden
        self.hidden, self.gru_hidden = hidden, gru_hidden
        in_dim = len(POOLED_TYPES) * hidden + GLOBAL_DIM + hidden + gru_hidden
        self.mlp = nn.Sequential(nn.Linear(in_dim, mlp_hidden), nn.ReLU(), nn.Linear(mlp_hidden, mlp_hidden), nn.ReLU(),
                                 nn.Linear(mlp_hidden, 1))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        for m in self.mlp:
            if hasattr(m, "reset_parameters"):
                m.reset_parameters()

    def forward(self, emb: dict[str, Tensor], batch: dict[str, Tensor], global_x: Tensor, crew_self: Tensor,
                h: Tensor) -> Tensor:
        B = global_x.shape[0]
        pooled = [global_mean_pool(emb[t], batch[t], size=B) for t in POOLED_TYPES]
        return self.mlp(torch.cat(pooled + [global_x, crew_self, h], -1)).squeeze(-1)

    @staticmethod
    def pool_stack(emb: dict[str, Tensor]) -> Tensor:
        """Stacked form of the pooling: ``emb`` {t: (N_t, B, H)} -> the mean embedding of each pooled
        node type, (B, len(POOLED_TYPES) * H)."""
        return torch.cat([rows.mean0(emb[t]) for t in POOLED_TYPES], -1)

    def head(self, pooled: Tensor, global_x: Tensor, crew_self: Tensor, h: Tensor) -> Tensor:
        """The MLP on ``[pooled, global_x, crew_self, h]`` (row-stable) -> (B,)."""
        return rows.mlp(self.mlp, torch.cat([pooled, global_x, crew_self, h], -1)).squeeze(-1)

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(hidden={self.hidden}, gru_hidden={self.gru_hidden})"
