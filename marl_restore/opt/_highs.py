"""A thin layer over highspy: a quiet solver, a model passed as sparse rows, the solution read back."""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["LinearModel", "Solution", "solve"]


@contextmanager
def _stdout_silenced():
    """HiGHS 1.16 writes its banner to the C-level stdout when the solver is built, before any
    option can be set: silence file descriptor 1 for that moment only."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # a captured or replaced stdout (pytest, notebooks)
        fd = 1
    sys.stdout.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


@dataclass
class LinearModel:
    """``min c x`` subject to ``row_lo <= A x <= row_hi``, ``lo <= x <= hi``, ``x[integer]`` integral."""

    c: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    A: sp.csr_matrix
    row_lo: np.ndarray
    row_hi: np.ndarray
    integer: np.ndarray | None = None


@dataclass(frozen=True)
class Solution:
    """What HiGHS returned.

    Attributes:
        status: HiGHS model status text (``"Optimal"``, ``"Time limit reached"``, ...).
        objective: objective value of the best solution found (nan without one).
        bound: a valid lower bound on the optimum (the objective itself for an LP solved to
            optimality; HiGHS's MIP dual bound for a MIP).
        x: the best solution found (empty without one).
        seconds: solve time.
        gap: HiGHS's relative MIP gap at the stop (0 for an LP solved to optimality, nan without
            a solution).
    """

    status: str
    objective: float
    bound: float
    x: np.ndarray
    seconds: float
    gap: float = float("nan")


def solve(model: LinearModel, time_limit_s: float = 60.0, threads: int = 1, mip_rel_gap: float = 1e-4,
          start: np.ndarray | None = None, start_cols: np.ndarray | None = None, hard_limit: bool = False) -> Solution:
    """Solve ``model`` with HiGHS (deterministic: one thread, fixed seed).

    ``start`` (with ``start_cols``: the values of those columns only) is a warm start: HiGHS
    completes the partial assignment into a feasible incumbent when it can, else ignores it.
    ``hard_limit``: HiGHS checks its ``time_limit`` only between some phases (a 360-binary epoch
    model ran 0.6 s past a 1 s limit in its root node). With it, interrupt callbacks of the MIP
    search, the simplex and the interior-point solver stop the solve at the deadline (status
    ``"Time limit reached"``, the best incumbent kept).
    """
    import highspy  # lazy: a native solver library, loaded only when a model is solved

    with _stdout_silenced():
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("time_limit", float(time_limit_s))
    h.setOptionValue("threads", int(threads))
    h.setOptionValue("random_seed", 0)
    h.setOptionValue("mip_rel_gap", float(mip_rel_gap))
    A = sp.csr_matrix(model.A)
    lp = highspy.HighsLp()
    lp.num_col_ = len(model.c)
    lp.num_row_ = A.shape[0]
    lp.col_cost_ = np.asarray(model.c, float)
    lp.col_lower_ = np.asarray(model.lo, float)
    lp.col_upper_ = np.asarray(model.hi, float)
    lp.row_lower_ = np.asarray(model.row_lo, float)
    lp.row_upper_ = np.asarray(model.row_hi, float)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.start_ = A.indptr.astype(np.int32)
    lp.a_matrix_.index_ = A.indices.astype(np.int32)
    lp.a_matrix_.value_ = A.data.astype(float)
    lp.a_matrix_.num_col_ = lp.num_col_
    lp.a_matrix_.num_row_ = lp.num_row_
    is_mip = model.integer is not None and bool(np.any(model.integer))
    if is_mip:
        lp.integrality_ = [highspy.HighsVarType.kInteger if v else highspy.HighsVarType.kContinuous
                           for v in np.asarray(model.integer, bool)]
    h.passModel(lp)
    if start is not None and is_mip:
        cols = np.arange(len(model.c)) if start_cols is None else np.asarray(start_cols, np.int64)
        vals = np.asarray(start, float)[cols] if len(start) == len(model.c) else np.asarray(start, float)
        h.setSolution(len(cols), cols.astype(np.int32), vals.astype(float))
    deadline = time.perf_counter() + float(time_limit_s)
    if hard_limit:

        def stop(event):
            if time.perf_counter() >= deadline:
                event.interrupt()

        h.cbMipInterrupt.subscribe(stop)
        h.cbSimplexInterrupt.subscribe(stop)
        h.cbIpmInterrupt.subscribe(stop)  # the analytic centre of central rounding (root) runs IPX
    h.run()
    status = h.modelStatusToString(h.getModelStatus())
    if hard_limit and status == "Interrupted by user":
        status = "Time limit reached"
    info = h.getInfo()
    has_x = info.primal_solution_status >= 2  # feasible
    x = np.asarray(h.getSolution().col_value, float) if has_x else np.zeros(0)
    obj = float(info.objective_function_value) if has_x else float("nan")
    if is_mip:
        bound = float(info.mip_dual_bound)
        gap = float(info.mip_gap) if has_x else float("nan")
    else:
        bound = obj if status == "Optimal" else float("-inf")
        gap = 0.0 if status == "Optimal" else float("nan")
    return Solution(status, obj, bound, x, float(h.getRunTime()), gap)
