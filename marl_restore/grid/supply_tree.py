"""The supply tree of a radial feeder: which branch feeds each energized bus, and from which side.

LinDistFlow (:mod:`.powerflow`) and the AC check (:mod:`.ac`) both walk the energized closed
network from the source. For one (energized buses, switch states) configuration the tree gives
the BFS order from the source, the feeding branch of every bus and its orientation (a branch is
walked ``to -> from`` when it is fed through a tie switch), the path matrix ``M`` (``M[j, b] = 1``
when branch ``b`` lies on the path from the source to bus ``j``) and the cumulative regulator tap
products. Trees are cached per feeder, keyed by the energized-bus and switch-state bytes.
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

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
    M: np.ndarray           # (n_on, n_used) path matrix over energized buses
    on_idx: np.ndarray      # indices of energized buses (rows of M)
    load_row: np.ndarray    # row of M for each load (-1 when its bus is de-energized)
    T: np.ndarray           # cumulative t^2 product per energized bus
    coef: np.ndarray        # drop coefficient c / (a T_parent) of each used branch
    r: np.ndarray
    x: np.ndarray

    @property
    def nbytes(self) -> int:
        """Memory held by the tree's arrays."""
        return int(sum(getattr(self, f).nbytes for f in self.__dataclass_fields__))


_DATA: "weakref.WeakKeyDictionary[object, FeederArrays]" = weakref.WeakKeyDictionary()
#: at most this many cached trees and states per feeder ...
CACHE_MAX = 4096
#: ... and at most this many bytes of cached trees per feeder (a tree's path matrix is dense: about
#: 134 kB on ieee123, so 4096 of them would be 0.55 GB per process; 60 hold what a few episodes reuse)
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
    # rows of M: energized buses in BFS order; columns: used branches in the order of their child
    row_of = np.full(d.nb, -1, np.int64)
    row_of[order] = np.arange(n_on)
    M = np.zeros((n_on, n_on - 1))
    col_of_child = np.full(d.nb, -1, np.int64)
    col_of_child[kids] = np.arange(n_on - 1)
    # A branch fed from its from-bus: W_to = t^2 (W_from - 2 d); fed from its to-bus (a
    # regulator walked backwards through a tie): W_from = W_to / t^2 - 2 d, with d = r P + x Q
    # of the flow in the fed direction. So W_child = a W_parent - 2 c d with (a, c) = (t^2, t^2)
    # forward and (1 / t^2, 1) backward.
    fwd = direction[used] > 0
    t2 = d.t2[used]
    a_mul = np.where(fwd, t2, 1.0 / t2)
    c_mul = np.where(fwd, t2, 1.0)
    T = np.ones(n_on)
    # BFS order: the parent's row is complete when the child is visited (done once per tree)
    for c, (j, i) in enumerate(zip(kids, par)):
        rj, ri = row_of[j], row_of[i]
        M[rj] = M[ri]
        M[rj, c] = 1.0
        T[rj] = T[ri] * a_mul[c]
    # with U = W / T: U_child = U_parent - 2 d c / (a T_parent)
    coef = c_mul / (a_mul * T[row_of[par]])
    load_row = row_of[d.load_bus]
    return SupplyTree(on.copy(), used, kids, par, direction, M, order, load_row, T, coef, d.r[used], d.x[used])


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
