"""Row-stable dense ops: each output row is the same bits however many rows are computed at once.

A CPU GEMM picks its kernel by the number of rows ``M``: for ``M`` below a small threshold (at
most 15 for the shapes of this package, with oneDNN / MKL as shipped with torch 2.x) and for
single-column outputs (a GEMV), the summation order, hence the last bits, change with ``M``.
Batched inference (several decisions in one forward) would then give a decision other bits
than the same decision alone, and a greedy action on a near-tie could depend on which other
decisions shared its batch. These helpers pad small row counts to :data:`MIN_ROWS` and compute
single-column outputs as a multiply-and-sum, so a decision's result does not depend on its batch
(``tests/models/test_stack.py`` checks it bit for bit). Likewise for sparse-dense products with
few columns and for sums over the node dimension. Padding costs nothing that matters: it only
happens when there are fewer than :data:`MIN_ROWS` rows (:data:`MIN_COLS` columns).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["MIN_ROWS", "MIN_COLS", "linear", "linear_sum", "mlp", "gru_cell", "spmm", "mean0"]

#: row counts below this are padded with zero rows (the GEMM takes its large-M path from here on)
MIN_ROWS = 16
#: a sparse-dense product's dense operand is padded to at least this many columns (below about 32
#: MKL's sparse kernel sums in another order)
MIN_COLS = 64


def _pad_rows(x: Tensor) -> Tensor:
    return torch.cat([x, x.new_zeros(MIN_ROWS - x.shape[0], x.shape[1])]) if x.shape[0] < MIN_ROWS else x


def linear(x: Tensor, weight: Tensor, bias: Tensor | None = None) -> Tensor:
    """``F.linear(x, weight, bias)`` over the last dim of ``x`` (any leading dims), row-stable."""
    if weight.shape[0] > 1 and x.numel() >= MIN_ROWS * x.shape[-1] > 0:
        return F.linear(x, weight, bias)
    lead = x.shape[:-1]
    x2 = x.reshape(-1, x.shape[-1])
    n = x2.shape[0]
    n_out = weight.shape[0]
    if n_out == 1:  # a GEMV: its reduction order depends on n; pad to a GEMM with MIN_ROWS outputs
        weight = torch.cat([weight, weight.new_zeros(MIN_ROWS - 1, weight.shape[1])])
        bias = None if bias is None else torch.cat([bias, bias.new_zeros(MIN_ROWS - 1)])
    y = F.linear(_pad_rows(x2), weight, bias)[:n, :n_out]
    return y.reshape(*lead, n_out)


def linear_sum(xs: list[Tensor], weights: list[Tensor], bias: Tensor | None = None) -> Tensor:
    """``sum_i F.linear(xs[i], weights[i]) + bias`` over the last dims (equal leading dims), row-stable:
    one GEMM per term accumulating into the same output (no concatenated copy of the inputs)."""
    lead = xs[0].shape[:-1]
    x2 = [x.reshape(-1, x.shape[-1]) for x in xs]
    n = x2[0].shape[0]
    if n < MIN_ROWS:
        x2 = [_pad_rows(x) for x in x2]
    y = F.linear(x2[0], weights[0], bias)
    for x, w in zip(x2[1:], weights[1:]):
        y = torch.addmm(y, x, w.t())
    return y[:n].reshape(*lead, weights[0].shape[0])


def mlp(seq: nn.Sequential, x: Tensor) -> Tensor:
    """An ``nn.Sequential`` of ``Linear`` and ``ReLU`` layers, row-stable."""
    for m in seq:
        if isinstance(m, nn.Linear):
            x = linear(x, m.weight, m.bias)
        elif isinstance(m, nn.ReLU):
            x = x.relu_()  # the previous Linear's fresh output, which its backward does not read
        else:
            raise TypeError(f"rows.mlp: {type(m).__name__} is not Linear or ReLU")
    return x


def spmm(op: Tensor, x: Tensor) -> Tensor:
    """``op @ x`` for a sparse (N_dst, N_src) ``op`` and ``x`` (N_src, ...) (trailing dims flattened), row-stable."""
    x2 = x.reshape(x.shape[0], -1)
    n = x2.shape[1]
    if n < MIN_COLS:
        x2 = torch.cat([x2, x2.new_zeros(x2.shape[0], MIN_COLS - n)], 1)
    return torch.sparse.mm(op, x2)[:, :n].reshape(op.shape[0], *x.shape[1:])


def mean0(x: Tensor) -> Tensor:
    """The mean over dim 0, summed strictly in order (``sum(0)``'s vectorised order depends on the
    other dims' sizes)."""
    return x.cumsum(0)[-1] / x.shape[0]


def gru_cell(cell: nn.GRUCell, x: Tensor, h: Tensor) -> Tensor:
    """``cell(x, h)`` for (B, I) and (B, G), row-stable."""
    n = x.shape[0]
    if n >= MIN_ROWS:
        return cell(x, h)
    return cell(_pad_rows(x), _pad_rows(h))[:n]
