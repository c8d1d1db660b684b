"""The coordination ablations of the network: IPPO's local critic, the node-wise MLP encoder, no memory."""

import pytest
import torch

from marl_restore.models import RestorationPolicyNet, collate, load_model, save_checkpoint
from marl_restore.models.checkpoint import CheckpointError, load_checkpoint, model_from_checkpoint
from marl_restore.models.critic import CRITICS
from marl_restore.models.encoder import ENCODERS
from marl_restore.models.graph import GLOBAL_DIM
from marl_restore.models.memory import MEMORIES
from marl_restore.train import config as train_config
from marl_restore.train.config import TrainConfig

from .test_models import K, tiny_edges, tiny_obs
from .test_stack import cases  # noqa: F401  (the fixture)

torch.set_num_threads(1)

VARIANTS = [dict(critic="local"), dict(encoder="mlp"), dict(memory="none"),
            dict(encoder="mlp", memory="none", critic="local")]


def _net(**kw):
    torch.manual_seed(0)
    return RestorationPolicyNet(hidden=16, layers=2, gru_hidden=12, **kw).eval()


def _tiny(obs_seed=0, **edit):
    from marl_restore.models import GraphBuilder

    o = tiny_obs(obs_seed)
    for block, (rows_, value) in edit.items():
        o["observation"][block][rows_] = value
    return GraphBuilder(tiny_edges(), K), o


def test_the_variant_names_agree_between_config_and_models():
    assert train_config.ENCODERS == ENCODERS and train_config.MEMORIES == MEMORIES
    assert train_config.CRITICS == tuple(CRITICS)


@pytest.mark.parametrize("kw", VARIANTS)
@pytest.mark.parametrize("case", ["tiny", "ieee13"])
def test_each_variant_gives_the_same_outputs_on_stacks_and_heterodata(cases, case, kw):  # noqa: F811
    b, obs, ks = cases[case]
    net = _net(**kw)
    h = torch.randn(len(obs), net.gru_hidden, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        ref = net(collate([b.build(o, k) for o, k in zip(obs, ks)]), h)
        out = net(b.stack(obs, ks), h)
        alone = [net(b.stack([o], [k]), h[i:i + 1]) for i, (o, k) in enumerate(zip(obs, ks))]
        actor_only = net(b.stack(obs, ks), h, value=False)
    torch.testing.assert_close(out.logits, ref.logits, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out.value, ref.value, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out.h, ref.h, rtol=1e-4, atol=1e-5)
    assert torch.equal(actor_only.logits, out.logits) and actor_only.value is None
    for i, a in enumerate(alone):  # row-stable: a decision's bits do not depend on its batch
        assert torch.equal(a.logits[0], out.logits[i]) and torch.equal(a.value[0], out.value[i])
    enc = net.encode(b.stack(obs, ks), value=False)  # the critic finished from an actor-only encoding
    torch.testing.assert_close(net.value_of(enc, out.h), out.value, rtol=0, atol=0)


def test_without_memory_the_past_state_changes_nothing():
    b, o = _tiny()
    h0, h1 = torch.zeros(1, 12), torch.randn(1, 12, generator=torch.Generator().manual_seed(3))
    for kind, same in (("none", True), ("gru", False)):
        net = _net(memory=kind)
        with torch.no_grad():
            a, c = net(b.stack([o], [0]), h0), net(b.stack([o], [0]), h1)
        assert torch.equal(a.logits, c.logits) == same and torch.equal(a.h, c.h) == same, kind
    net = _net(memory="none")
    x = torch.randn(2, net.memory.in_dim)
    torch.testing.assert_close(net.memory(x, torch.zeros(2, 12)), torch.tanh(net.memory.lin(x)))


def test_the_local_critic_does_not_see_what_lies_beyond_the_crews_receptive_field():
    """With two rounds, a crew's embedding reads its road node, that node's components, roads and
    crews; the buses are three hops away. IPPO's critic reads the crew only; MAPPO's pools the buses."""
    b, o = _tiny()
    _, o2 = _tiny(bus=(slice(None), 7.0))
    for critic, same in (("local", True), ("central", False)):
        net = _net(critic=critic)
        with torch.no_grad():
            v1 = net(b.stack([o], [0]), torch.zeros(1, 12)).value
            v2 = net(b.stack([o2], [0]), torch.zeros(1, 12)).value
        assert torch.equal(v1, v2) == same, critic
    net = _net(critic="local")
    assert net.critic.mlp[0].in_features == GLOBAL_DIM + 16 + 12  # global, crew, memory


def test_the_mlp_encoder_embeds_each_node_from_its_own_features():
    b, o = _tiny()
    _, o2 = _tiny(bus=(slice(None), 7.0), road=(slice(None), 3.0))
    for encoder, same in (("mlp", True), ("gnn", False)):
        net = _net(encoder=encoder)
        with torch.no_grad():
            e1 = net.encoder.forward_stack(b.stack([o], [0]))[0]
            e2 = net.encoder.forward_stack(b.stack([o2], [0]))[0]
        assert torch.equal(e1["component"], e2["component"]) == same, encoder
        assert torch.equal(e1["crew"], e2["crew"]) == same, encoder


@pytest.mark.parametrize("kw", VARIANTS)
def test_variants_round_trip_through_checkpoints(tmp_path, kw):
    net = _net(**kw)
    cfg = TrainConfig(**kw).validate()
    assert RestorationPolicyNet(**cfg.model_kwargs()).config() == {**RestorationPolicyNet().config(), **kw}
    save_checkpoint(tmp_path / "v.pt", net, None, cfg, 3, None)
    back = load_model(tmp_path / "v.pt")
    assert back.config() == net.config() and all(back.config()[k] == v for k, v in kw.items())
    for k, v in net.state_dict().items():
        assert torch.equal(back.state_dict()[k], v), k


def test_the_default_network_keeps_its_config_keys():
    """Checkpoints of the default network carry the same model_config as before the ablations."""
    assert set(RestorationPolicyNet().config()) == {"hidden", "layers", "conv", "gru_hidden", "heads"}


def test_bad_variants_are_refused_in_one_line(tmp_path):
    for key in ("encoder", "memory", "critic"):
        with pytest.raises(ValueError, match=f"TrainConfig.{key} = 'x': choose one of"):
            TrainConfig(**{key: "x"}).validate()
        with pytest.raises(ValueError, match=f"{key} must be one of"):
            RestorationPolicyNet(**{key: "x"})
    save_checkpoint(tmp_path / "v.pt", _net(critic="local"), None, TrainConfig(), 1, None)
    ck = load_checkpoint(tmp_path / "v.pt")
    ck["model_config"]["critic"] = "oracle"
    with pytest.raises(CheckpointError, match="model_config critic = 'oracle' is not one of central, local"):
        model_from_checkpoint(ck, "v.pt")
    ck["model_config"]["critic"] = "central"  # a local critic's weights do not fit a central one
    with pytest.raises(CheckpointError, match="state_dict does not match"):
        model_from_checkpoint(ck, "v.pt")
