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
    n_out = weight.shape[0]
    if n_out < MIN_ROWS:
        # a GEMV, or a GEMM with few outputs, sums in an order that depends on the row count (a GEMV)
        # or on where each row lies in memory (MKL's narrow kernels on AVX-512 and AVX2 machines alike):
        # pad to MIN_ROWS outputs with zero weights, whose kernel is stable
        weight = torch.cat([weight, weight.new_zeros(MIN_ROWS - n_out, weight.shape[1])])
        bias = None if bias is None else torch.cat([bias, bias.new_zeros(MIN_ROWS - n_out)])
    k = x.shape[-1]
    if n_out < MIN_ROWS and k % MIN_ROWS:  # and their inputs to whole 64-byte rows
        x = F.pad(x, (0, MIN_ROWS - k % MIN_ROWS))
        weight = F.pad(weight, (0, MIN_ROWS - k % MIN_ROWS))
    if x.numel() >= MIN_ROWS * x.shape[-1] > 0:
        y = F.linear(x, weight, bias)
        return y if n_out >= MIN_ROWS else y[..., :n_out]
    lead = x.shape[:-1]
    x2 = x.reshape(-1, x.shape[-1])
    n = x2.shape[0]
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
    n_out = weights[0].shape[0]
    if n_out < MIN_ROWS:  # few outputs: pad them, as in :func:`linear`
        weights = [torch.cat([w, w.new_zeros(MIN_ROWS - n_out, w.shape[1])]) for w in weights]
        bias = None if bias is None else torch.cat([bias, bias.new_zeros(MIN_ROWS - n_out)])
    y = F.linear(x2[0], weights[0], bias)
    for x, w in zip(x2[1:], weights[1:]):
        y = torch.addmm(y, x, w.t())
    return y[:n, :n_out].reshape(*lead, n_out)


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


def _sparse_mm(op: Tensor, x: Tensor) -> Tensor:
    # addmm into an uninitialised output with beta=0 skips torch.sparse.mm's zero fill
    return torch.addmm(x.new_empty(op.shape[0], x.shape[1]), op, x, beta=0)


class _SpMM(torch.autograd.Function):
    """``op @ x`` with the gradient ``op_t @ grad`` -- or, when ``op_t`` is an index (an incidence
    matrix: one entry 1 per column), ``grad[op_t]`` -- given once, not converted at every backward
    pass as ``torch.sparse.mm``'s own gradient does."""

    @staticmethod
    def forward(ctx, op, op_t, x):
        ctx.op_t = op_t
        return _sparse_mm(op, x)

    @staticmethod
    def backward(ctx, grad):
        op_t = ctx.op_t
        return None, None, grad.index_select(0, op_t) if op_t.layout == torch.strided else _sparse_mm(op_t, grad.contiguous())


def spmm(op: Tensor, x: Tensor, op_t: Tensor | None = None) -> Tensor:
    """``op @ x`` for a sparse (N_dst, N_src) ``op`` and ``x`` (N_src, ...) (trailing dims flattened),
    row-stable. ``op_t`` serves the gradient when ``x`` requires one: the transpose of ``op``, or,
    for an incidence ``op`` (each column one entry 1), the row of each column (then ``grad[op_t]``)."""
    x2 = x.reshape(x.shape[0], -1)
    n = x2.shape[1]
    if n < MIN_COLS:
        x2 = torch.cat([x2, x2.new_zeros(x2.shape[0], MIN_COLS - n)], 1)
    y = _SpMM.apply(op, op_t, x2) if op_t is not None and x2.requires_grad else _sparse_mm(op, x2)
    return y[:, :n].reshape(op.shape[0], *x.shape[1:])


def mean0(x: Tensor) -> Tensor:
    """The mean over dim 0, row-stable: ``sum(0)`` vectorises over the other dims, flattened, in an
    order that depends on their size unless it is a multiple of 64 floats -- so they are padded to one."""
    x2 = x.reshape(x.shape[0], -1)
    n = x2.shape[1]
    if n % MIN_COLS:
        x2 = torch.cat([x2, x2.new_zeros(x2.shape[0], MIN_COLS - n % MIN_COLS)], 1)
    return (x2.sum(0)[:n] / x.shape[0]).reshape(x.shape[1:])


def gru_cell(cell: nn.GRUCell, x: Tensor, h: Tensor) -> Tensor:
    """``cell(x, h)`` for (B, I) and (B, G), row-stable."""
    n = x.shape[0]
    if n >= MIN_ROWS:
        return cell(x, h)
    return cell(_pad_rows(x), _pad_rows(h))[:n]
