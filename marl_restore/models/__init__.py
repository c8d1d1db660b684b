"""Graph policy models: decision graphs, a heterogeneous GNN encoder, crew actor, GRU memory, critic, checkpoints.

Layer: above ``envs`` (it reads the observation layout), below ``policies``. One set of weights
runs on any feeder and any crew count (nothing is sized by n_buses, n_components or K).

Two input formats give the same outputs: a PyG :class:`HeteroData` per decision (any mix of
feeders, collated), and the fixed-topology :class:`GraphStack` of many decisions on one feeder
(:meth:`GraphBuilder.stack`; the fast path for inference and training, row-stable, see :mod:`.rows`).
"""

from .actor import CrewActor, PairScorer, assemble_actions, masked_distribution, masked_logits, select_actions
from .checkpoint import (SCHEMA_VERSION, CheckpointError, load_checkpoint, load_model, model_from_checkpoint,
                         save_checkpoint)
from .critic import CentralCritic
from .encoder import HeteroEncoder
from .graph import (EDGE_ATTR_TYPES, MESSAGE_EDGE_TYPES, NODE_DIMS, PAIR_COLUMNS, GraphBuilder, GraphStack, Topology,
                    builder_for, collate, stack_observations)
from .memory import CrewMemory
from .policy_net import Encoding, PolicyOutput, RestorationPolicyNet

__all__ = ["CentralCritic", "CheckpointError", "CrewActor", "CrewMemory", "EDGE_ATTR_TYPES", "Encoding", "GraphBuilder",
           "GraphStack", "HeteroEncoder", "MESSAGE_EDGE_TYPES", "NODE_DIMS", "PAIR_COLUMNS", "PairScorer", "PolicyOutput",
           "RestorationPolicyNet", "SCHEMA_VERSION", "Topology", "assemble_actions", "builder_for", "collate",
           "load_checkpoint", "load_model", "masked_distribution", "masked_logits", "model_from_checkpoint",
           "save_checkpoint", "select_actions", "stack_observations"]
