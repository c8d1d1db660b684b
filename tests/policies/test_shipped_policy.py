"""The shipped ieee123 checkpoint on a hand-built case."""

import torch

from marl_restore.envs.observation import ObservationBuilder
from marl_restore.grid import load_feeder
from marl_restore.hazards import handbuilt_scenario
from marl_restore.models.checkpoint import load_model
from marl_restore.policies import LearnedPolicy, pretrained_path
from marl_restore.sim import SimConfig, Simulator


def test_shipped_ieee123_policy_isolates_a_breaker_zone_fault():
    """The shipped ieee123 policy learned switching: with one known fault below Sw2 (whole feeder dark,
    8 h repair ahead) the first crew opens Sw2, which brings 1.5 MW back within minutes."""
    torch.set_num_threads(1)
    f = load_feeder("ieee123")
    sim = Simulator(f, SimConfig(n_crews=12))
    sim.reset(handbuilt_scenario(f, {"pole:L52:1": 8.0}, estimate_h=8.0))
    ob = ObservationBuilder(sim)
    pol = LearnedPolicy(net=load_model(pretrained_path("ieee123")))
    agents = tuple(f"crew_{k}" for k in range(12))
    pol.reset({"agents": agents, "n_crews": 12, "graph_edges": ob.graph_edges(), "feeder": f.name})
    k = sim.due_crews()[0]
    assert pol.act(ob.observe(k), f"crew_{k}") == sim.layout.switch_action(f.topology.switch_names.index("Sw2"))
