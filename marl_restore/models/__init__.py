"""Graph policy models: decision graphs, a heterogeneous GNN encoder, crew actor, GRU memory, critic.

One set of weights runs on any feeder and any crew count (nothing is sized by n_buses,
n_components or K).
"""

from .actor import CrewActor, PairScorer, assemble_actions, masked_distribution, masked_logits, select_actions
from .critic import CentralCritic
from .encoder import HeteroEncoder
from .graph import EDGE_ATTR_TYPES, MESSAGE_EDGE_TYPES, NODE_DIMS, PAIR_COLUMNS, GraphBuilder, collate
from .memory import CrewMemory
from .policy_net import GraphPolicy, PolicyOutput, RestorationPolicyNet

__all__ = ["CentralCritic", "CrewActor", "CrewMemory", "EDGE_ATTR_TYPES", "GraphBuilder", "GraphPolicy",
           "HeteroEncoder", "MESSAGE_EDGE_TYPES", "NODE_DIMS", "PAIR_COLUMNS", "PairScorer", "PolicyOutput",
           "RestorationPolicyNet", "assemble_actions", "collate", "masked_distribution", "masked_logits",
           "select_actions"]
