"""marl_restore: post-storm distribution restoration with multi-agent reinforcement learning.

The subpackages are layers; each imports only the ones below it::

    grid -> hazards -> sim -> envs -> models -> policies -> train | replay -> eval -> cli

``grid`` (feeders, topology, power flow, roads), ``hazards`` (storms -> ``Scenario``), ``sim``
(the event-driven simulator, no RL library), ``envs`` (the PettingZoo adapter), ``models`` (the
GNN and checkpoints), ``policies`` (the Policy protocol, heuristics, the learned-policy adapter,
the one episode loop), ``train`` (MAPPO), ``replay`` (recording, inspection, the HTML viewer),
``eval`` (the runner, statistics, tables). ``workers`` is the one process pool and ``_atomic``
the safe file writer; both import nothing from the rest.
"""

__version__ = "0.8.1"
__all__ = ["__version__"]
