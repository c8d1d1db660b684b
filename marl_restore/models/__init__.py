"""Graph policy models: decision graphs, a heterogeneous GNN encoder, crew actor, GRU memory, critic, checkpoints.

Layer: above ``envs`` (it reads the observation layout), below ``policies``. One set of weights
runs on any feeder and any crew count (nothing is sized by n_buses, n_components or K).
"""

from .actor import CrewActor, PairScorer, assemble_actions, masked_distribution, masked_logits, select_actions
from .checkpoint import (SCHEMA_VERSION, CheckpointError, load_checkpoint, load_model, model_from_checkpoint,
                         save_checkpoint)
from .critic import CentralCritic
from .encoder import HeteroEncoder
from .graph import EDGE_ATTR_TYPES, MESSAGE_EDGE_TYPES, NODE_DIMS, PAIR_COLUMNS, GraphBuilder, collate
from .memory import CrewMemory
from .policy_net import PolicyOutput, RestorationPolicyNet

__all__ = ["CentralCritic", "CheckpointError", "CrewActor", "CrewMemory", "EDGE_ATTR_TYPES", "GraphBuilder",
           "HeteroEncoder", "MESSAGE_EDGE_TYPES", "NODE_DIMS", "PAIR_COLUMNS", "PairScorer", "PolicyOutput",
           "RestorationPolicyNet", "SCHEMA_VERSION", "assemble_actions", "collate", "load_checkpoint", "load_model",
           "masked_distribution", "masked_logits", "model_from_checkpoint", "save_checkpoint", "select_actions"]
