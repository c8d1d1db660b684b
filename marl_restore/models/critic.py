"""Critics: the centralized, agent-specific one of MAPPO and the local one of IPPO."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch_geometric.nn import global_mean_pool

from . import rows
from .graph import GLOBAL_DIM

__all__ = ["CentralCritic", "LocalCritic", "CRITICS", "make_critic"]

POOLED_TYPES = ("bus", "component", "road", "crew")


class CentralCritic(nn.Module):
    r"""Value of the acting crew's decision.

    Input: the mean embedding of each node type (bus, component, road, crew; 4H), the global
    features (11), the acting crew's embedding (H) and its GRU state (G) -> MLP -> scalar.

    Shapes: ``emb`` {t: (N_t, H)}, ``batch`` {t: (N_t,)}, ``global_x`` (B, 11), ``crew_self``
    (B, H), ``h`` (B, G) -> (B,).
    """

    #: the node types whose mean embedding the critic reads
    pooled_types: tuple[str, ...] = POOLED_TYPES

    def __init__(self, hidden: int = 64, gru_hidden: int = 128, mlp_hidden: int | None = None):
        super().__init__()
        mlp_hidden = mlp_hidden or 2 * hidden
        self.hidden, self.gru_hidden = hidden, gru_hidden
        in_dim = len(self.pooled_types) * hidden + GLOBAL_DIM + hidden + gru_hidden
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
        pooled = [global_mean_pool(emb[t], batch[t], size=B) for t in self.pooled_types]
        return self.mlp(torch.cat(pooled + [global_x, crew_self, h], -1)).squeeze(-1)

    def pool_stack(self, emb: dict[str, Tensor]) -> Tensor:
        """Stacked form of the pooling: ``emb`` {t: (N_t, B, H)} -> the mean embedding of each pooled
        node type, (B, len(pooled_types) * H)."""
        if not self.pooled_types:
            e = emb["crew"]
            return e.new_zeros(e.shape[1], 0)
        return torch.cat([rows.mean0(emb[t]) for t in self.pooled_types], -1)

    def head(self, pooled: Tensor, global_x: Tensor, crew_self: Tensor, h: Tensor) -> Tensor:
        """The MLP on ``[pooled, global_x, crew_self, h]`` (row-stable) -> (B,)."""
        return rows.mlp(self.mlp, torch.cat([pooled, global_x, crew_self, h], -1)).squeeze(-1)

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(hidden={self.hidden}, gru_hidden={self.gru_hidden})"


class LocalCritic(CentralCritic):
    r"""IPPO's critic: the value of the acting crew's decision from what that crew's actor reads
    itself, its own embedding (H), its memory (G) and the global features (GLOBAL_DIM), without the mean
    embeddings of the whole graph that :class:`CentralCritic` adds.

    Shapes: as :class:`CentralCritic` (``emb`` and ``batch`` are accepted and not read).
    """

    pooled_types = ()


#: ``"central"``: MAPPO's critic over the pooled graph; ``"local"``: IPPO's, on the crew's own view
CRITICS = {"central": CentralCritic, "local": LocalCritic}


def make_critic(kind: str, hidden: int, gru_hidden: int) -> CentralCritic:
    if kind not in CRITICS:
        raise ValueError(f"critic must be one of {tuple(CRITICS)}, got {kind!r}")
    return CRITICS[kind](hidden, gru_hidden)
