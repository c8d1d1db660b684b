r"""Semi-MDP generalized advantage estimation over one crew's decision epochs.

Between decision ``t`` and the crew's next decision ``t+1`` the clock advances ``dt_t`` hours, so
the per-hour discount ``gamma`` compounds to :math:`\gamma^{dt_t}`:

.. math::

    \delta_t = r_t + \gamma^{dt_t} V_{t+1} (1 - d_t) - V_t, \qquad
    A_t = \delta_t + \gamma^{dt_t} \lambda (1 - d_t) A_{t+1}, \qquad R_t = A_t + V_t

where ``r_t`` is the team reward accrued from decision ``t`` until the crew's next decision and
``d_t`` says the episode ended before it. ``V_{T}`` (after the last stored decision) is
``last_value``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["compute_gae"]


def compute_gae(rewards, values, dones, dt_h, last_value: float, gamma: float, lam: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and returns (both (T,) float64) of one trajectory.

    Args:
        rewards: (T,) reward accrued from each decision to the next one of the same crew.
        values: (T,) critic values at each decision.
        dones: (T,) 1 where the episode ended before the next decision (no bootstrap).
        dt_h: (T,) hours from each decision to the next (or to the episode end).
        last_value: value of the state after the last decision (ignored where ``dones[-1]``).
        gamma: discount per hour.
        lam: GAE lambda.
    """
    r = np.asarray(rewards, np.float64)
    v = np.asarray(values, np.float64)
    d = np.asarray(dones, np.float64)
    dt = np.asarray(dt_h, np.float64)
    if not (r.shape == v.shape == d.shape == dt.shape) or r.ndim != 1:
        raise ValueError(f"compute_gae: rewards {r.shape}, values {v.shape}, dones {d.shape}, dt_h {dt.shape} "
                         "must all be the same (T,) shape")
    if np.any(dt < 0):
        raise ValueError("compute_gae: dt_h must be >= 0")
    T = r.shape[0]
    adv = np.zeros(T, np.float64)
    disc = np.power(gamma, dt)
    next_value, next_adv = float(last_value), 0.0
    for t in range(T - 1, -1, -1):
        nonterminal = 1.0 - d[t]
        delta = r[t] + disc[t] * next_value * nonterminal - v[t]
        next_adv = delta + disc[t] * lam * nonterminal * next_adv
        adv[t] = next_adv
        next_value = v[t]
    return adv, adv + v
