"""Lognormal fragility curves and the union of hazard probabilities.

Paper eqs. (windfrag), (floodfrag) and the combination in eq. (copula):
``P(damage | x) = Phi(ln(x / x50) / beta)`` and ``p = 1 - prod_h (1 - p_h)``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

__all__ = ["lognormal_fragility", "union_probability"]


def lognormal_fragility(x, x50, beta) -> np.ndarray:
    """Lognormal fragility ``Phi(ln(x / x50) / beta)``, broadcast over all arguments.

    Args:
        x: Hazard intensity (wind in m/s or depth in m; any unit matching ``x50``).
            Values ``<= 0`` give probability 0.
        x50: Median capacity (> 0). ``inf`` means immune (probability 0).
        beta: Lognormal dispersion (> 0).

    Returns:
        Exceedance probability in [0, 1], broadcast shape of the inputs.

    Raises:
        ValueError: If any ``x50 <= 0`` or ``beta <= 0`` (or NaN).
    """
    x = np.asarray(x, dtype=float)
    x50 = np.asarray(x50, dtype=float)
    beta = np.asarray(beta, dtype=float)
    if not np.all(x50 > 0):
        raise ValueError(f"x50 must be > 0 (inf = immune), got {x50}")
    if not np.all(beta > 0):
        raise ValueError(f"beta must be > 0, got {beta}")
    x, x50, beta = np.broadcast_arrays(x, x50, beta)
    out = np.zeros(x.shape, dtype=float)
    ok = (x > 0) & np.isfinite(x50)
    with np.errstate(divide="ignore"):
        out[ok] = ndtr(np.log(x[ok] / x50[ok]) / beta[ok])
    out[np.isnan(x)] = np.nan
    return out


def union_probability(*p) -> np.ndarray:
    """Probability that at least one of several independent hazards causes damage.

    Args:
        *p: One or more probability arrays in [0, 1], broadcast together.

    Returns:
        ``1 - prod_h (1 - p_h)`` elementwise.

    Raises:
        ValueError: If no argument is given or a value lies outside [0, 1].
    """
    if len(p) == 0:
        raise ValueError("union_probability needs at least one probability array")
    arrays = [np.asarray(a, dtype=float) for a in p]
    for i, a in enumerate(arrays):
        if not np.all((a >= 0) & (a <= 1)):
            raise ValueError(f"p[{i}] must lie in [0, 1], got {a}")
    surv = np.ones(np.broadcast_shapes(*(a.shape for a in arrays)))
    for a in arrays:
        surv = surv * (1.0 - a)
    return 1.0 - surv
