"""The supply tree of a radial feeder: which branch feeds each energized bus, and from which side.

LinDistFlow (:mod:`.powerflow`) and the AC check (:mod:`.ac`) both walk the energized closed
network from the source. For one (energized buses, switch states) configuration the tree gives
the BFS order from the source, the feeding branch of every bus and its orientation (a branch is
walked ``to -> from`` when it is fed through a tie switch), the cumulative regulator tap products,
and one sparse LU of the triangular matrix ``B = I - C`` (``C[c, d] = 1`` when branch ``c`` feeds
branch ``d``). With ``M`` the path matrix (``M[j, b] = 1`` when branch ``b`` lies on the path from
the source to bus ``j``), :meth:`SupplyTree.subtree_sum` is ``x @ M = B^-1 x`` (flows) and
:meth:`SupplyTree.path_sum` is ``M @ y = B^-T y`` (voltage drops): time and memory linear in the
feeder size (a dense ``M`` of the 2,522-bus IEEE 8500 is 51 MB). ``M`` itself is built only on
request. Trees are cached per feeder, keyed by the energized-bus and switch-state bytes.
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order
from scipy.sparse.linalg import splu

from .feeder import S_BASE_KVA

__all__ = ["FeederArrays", "SupplyTree", "NonRadialError", "feeder_arrays", "supply_tree", "CACHE_MAX",
           "CACHE_MAX_BYTES"]


class NonRadialError(ValueError):
    """The energized closed network contains a loop (LinDistFlow needs a radial network)."""


class FeederArrays:
    """Topology-independent arrays of one feeder and the spanning-tree cache."""

    def __init__(self, feeder):
        self.nb, self.nl = feeder.n_buses, feeder.n_branches
        self.ends = feeder.branch_ends
        self.r = np.array([b.r_pu for b in feeder.branches], float)
        self.x = np.array([b.x_pu for b in feeder.branches], float)
        self.t2 = np.array([b.tap_pu ** 2 for b in feeder.branches], float)
        rating = np.array([b.rating_kva for b in feeder.branches], float)
        self.inv_rating = np.where(np.isfinite(rating) & (rating > 0), 1.0 / rating, 0.0)
        self.switch_branch = feeder.topology.switch_branch  # switch branches and load-break switches on lines
        self.source = feeder.bus_index[feeder.source_bus]
        self.load_bus = np.array([feeder.bus_index[ld.bus] for ld in feeder.loads], np.int64)
        self.load_p = np.array([ld.kw for ld in feeder.loads], float) / S_BASE_KVA
        self.load_q = np.array([ld.kvar for ld in feeder.loads], float) / S_BASE_KVA
        self.cap_q = feeder.bus_cap_kvar / S_BASE_KVA
        self.nph_branch = np.array([b.n_phases for b in feeder.branches], np.int64)
        self.nph_bus = np.array([b.n_phases for b in feeder.buses], np.int64)
        self.no_damage = np.zeros(feeder.components.n, bool)
        self.trees: OrderedDict[bytes, SupplyTree] = OrderedDict()  # LRU, bounded by CACHE_MAX_BYTES
        self.tree_bytes = 0
        self.states: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}


@dataclass
class SupplyTree:
    """The spanning tree of the energized closed network, from the source (see the module docstring)."""

    on: np.ndarray          # energized bus mask
    used: np.ndarray        # branch indices in the tree (one per non-source energized bus)
    child: np.ndarray       # bus fed by each used branch
    parent: np.ndarray      # bus feeding each used branch
    direction: np.ndarray   # (n_branches,) +1/-1/0
    on_idx: np.ndarray      # indices of energized buses (rows), BFS order, the source first
    load_row: np.ndarray    # row of each load (-1 when its bus is de-energized)
    T: np.ndarray           # cumulative t^2 product per energized bus
    coef: np.ndarray        # drop coefficient c / (a T_parent) of each used branch
    r: np.ndarray
    x: np.ndarray
    lu: object              # scipy SuperLU of B (natural order: no fill-in); None without branches
    child_row: np.ndarray   # row of each used branch's child bus
    parent_row: np.ndarray  # row of each used branch's parent bus
    send_mul: np.ndarray    # W at the impedance's sending end = W_parent * send_mul
    starved: np.ndarray     # per row: a branch with fewer phases than the bus lies on its path

    def subtree_sum(self, x_rows: np.ndarray) -> np.ndarray:
        """Per used branch: the sum of ``x_rows`` (one value per row) over the buses it feeds (``x @ M``)."""
        if not len(self.used):
            return np.zeros(0)
        return self.lu.solve(np.ascontiguousarray(x_rows[self.child_row], dtype=float))

    def path_sum(self, y_cols: np.ndarray) -> np.ndarray:
        """Per row: the sum of ``y_cols`` (one value per used branch) on its path from the source (``M @ y``)."""
        out = np.zeros(len(self.on_idx))
        if len(self.used):
            out[self.child_row] = self.lu.solve(np.ascontiguousarray(y_cols, dtype=float), trans="T")
        return out

    @property
    def M(self) -> np.ndarray:
        """The dense path matrix (n_on, n_used); quadratic memory, built on each request."""
        n = len(self.used)
        out = np.zeros((len(self.on_idx), n))
        if n:
            out[self.child_row] = self.lu.solve(np.eye(n), trans="T")  # column c: path sums of e_c
        return out

    @property
    def nbytes(self) -> int:
        """Memory held by the tree: its arrays and the factors of its LU (about 16 bytes per entry)."""
        arrays = sum(getattr(self, f).nbytes for f in self.__dataclass_fields__
                     if isinstance(getattr(self, f), np.ndarray))
        return int(arrays + (16 * (self.lu.L.nnz + self.lu.U.nnz) if self.lu is not None else 0))


_DATA: "weakref.WeakKeyDictionary[object, FeederArrays]" = weakref.WeakKeyDictionary()
#: at most this many cached trees and states per feeder ...
CACHE_MAX = 4096
#: ... and at most this many bytes of cached trees per feeder (about 13 kB per ieee123 tree and 400 kB
#: per ieee8500 tree, since the path matrix is no longer kept dense)
CACHE_MAX_BYTES = 8 * 2**20


def feeder_arrays(feeder) -> FeederArrays:
    """The topology-independent arrays of ``feeder`` (built once per feeder)."""
    d = _DATA.get(feeder)
    if d is None:
        d = _DATA[feeder] = FeederArrays(feeder)
    return d


def _build_tree(feeder, d: FeederArrays, on: np.ndarray, switch_closed: np.ndarray,
                open_branches: np.ndarray | None = None) -> SupplyTree:
    closed = np.ones(d.nl, bool)
    closed[d.switch_branch] = switch_closed
    if open_branches is not None:
        closed[open_branches] = False
    ends = d.ends
    live = closed & on[ends[:, 0]] & on[ends[:, 1]]
    ids = np.flatnonzero(live)
    n_on = int(on.sum())
    if len(ids) != n_on - 1:
        # not a tree: a loop (too many branches) or an energized bus that is not connected
        names = [feeder.branches[k].name for k in ids if feeder.branches[k].kind == "switch"]
        raise NonRadialError(
            f"the energized closed network of {feeder.name} has {n_on} buses and {len(ids)} branches; "
            f"it must be a tree (closed switches on it: {', '.join(names) or 'none'})")
    a, b = ends[ids, 0], ends[ids, 1]
    adj = sp.csr_matrix((np.concatenate([ids, ids]) + 1, (np.concatenate([a, b]), np.concatenate([b, a]))),
                        shape=(d.nb, d.nb))
    order, pred = breadth_first_order(adj, d.source, directed=False, return_predecessors=True)
    if len(order) != n_on:
        raise NonRadialError(f"{n_on - len(order)} energized bus(es) of {feeder.name} are not connected to the source")
    kids = order[1:]
    par = pred[kids]
    vals = adj[par, kids]
    vals = vals.toarray() if sp.issparse(vals) else np.asarray(vals)  # one child: scipy returns a sparse matrix
    used = vals.ravel().astype(np.int64) - 1
    direction = np.zeros(d.nl, np.int64)
    direction[used] = np.where(ends[used, 0] == par, 1, -1)
    # rows: energized buses in BFS order; columns: used branches in the order of their child
    row_of = np.full(d.nb, -1, np.int64)
    row_of[order] = np.arange(n_on)
    n_used = n_on - 1
    col_of_child = np.full(d.nb, -1, np.int64)
    col_of_child[kids] = np.arange(n_used)
    # A branch fed from its from-bus: W_to = t^2 (W_from - 2 d); fed from its to-bus (a
    # regulator walked backwards through a tie): W_from = W_to / t^2 - 2 d, with d = r P + x Q
    # of the flow in the fed direction. So W_child = a W_parent - 2 c d with (a, c) = (t^2, t^2)
    # forward and (1 / t^2, 1) backward.
    fwd = direction[used] > 0
    t2 = d.t2[used]
    a_mul = np.where(fwd, t2, 1.0 / t2)
    c_mul = np.where(fwd, t2, 1.0)
    # B = I - C, C[pb(c), c] = 1 for the branch pb(c) feeding branch c's parent bus (BFS: pb(c) < c)
    pb = col_of_child[par]
    inner = np.flatnonzero(pb >= 0)
    lu = None
    if n_used:
        B = sp.csc_matrix((np.r_[np.ones(n_used), -np.ones(len(inner))],
                           (np.r_[np.arange(n_used), pb[inner]], np.r_[np.arange(n_used), inner])),
                          shape=(n_used, n_used))
        lu = splu(B, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    T = np.ones(n_on)
    # the branch impedance sits on the from side of the ideal tap: fed backwards, it sees W_to / t^2
    tree = SupplyTree(on.copy(), used, kids, par, direction, order, row_of[d.load_bus], T, np.zeros(0), d.r[used],
                      d.x[used], lu, row_of[kids], row_of[par], np.where(fwd, 1.0, 1.0 / t2), np.zeros(n_on, bool))
    if n_used:
        T[:] = np.exp(tree.path_sum(np.log(a_mul)))   # cumulative products along the paths
        T[0] = 1.0
    # with U = W / T: U_child = U_parent - 2 d c / (a T_parent)
    tree.coef = c_mul / (a_mul * T[row_of[par]])
    # phase coverage: a bus with k phases is starved when a branch with fewer than k lies on its path
    if n_used:
        nph_row = d.nph_bus[order]
        for k in (1, 2):
            tree.starved |= (tree.path_sum((d.nph_branch[used] <= k).astype(float)) > 0.5) & (nph_row > k)
    return tree


def supply_tree(feeder, bus_energized: np.ndarray, switch_closed: np.ndarray,
                open_branches: np.ndarray | None = None) -> SupplyTree:
    """The (cached) supply tree of ``feeder`` for an energized-bus mask and switch states.

    ``open_branches``: further branches that are open (blown fuses).

    Raises:
        NonRadialError: the energized closed network is not a tree.
    """
    d, on, switch_closed = feeder_arrays(feeder), np.asarray(bus_energized, bool), np.asarray(switch_closed, bool)
    key = on.tobytes() + b"|" + switch_closed.tobytes()
    if open_branches is not None and len(open_branches):
        open_branches = np.asarray(open_branches, np.int64)
        key += b"|" + open_branches.tobytes()
    else:
        open_branches = None
    t = d.trees.get(key)
    if t is not None:
        d.trees.move_to_end(key)
        return t
    t = _build_tree(feeder, d, on, switch_closed, open_branches)
    d.trees[key] = t
    d.tree_bytes += t.nbytes
    while len(d.trees) > 1 and (d.tree_bytes > CACHE_MAX_BYTES or len(d.trees) > CACHE_MAX):
        _, old = d.trees.popitem(last=False)  # least recently used
        d.tree_bytes -= old.nbytes
    return t
