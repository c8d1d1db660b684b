import os

import pytest
import torch

import marl_restore
from marl_restore.models import RestorationPolicyNet
from marl_restore.models import checkpoint as ckmod
from marl_restore.models.checkpoint import SCHEMA_VERSION, CheckpointError, load_checkpoint, load_model, save_checkpoint
from marl_restore.train.config import TrainConfig


def _net():
    torch.manual_seed(0)
    return RestorationPolicyNet(hidden=8, layers=1, gru_hidden=8)


def _save(path, net=None, **kw):
    net = net or _net()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    cfg = TrainConfig(feeders=("ieee13",), crews=(3,), hidden=8, layers=1, gru_hidden=8)
    return save_checkpoint(path, net, opt, cfg, kw.get("update", 7), kw.get("best", -1.5),
                           {"value_norm": {"mean": 1.0, "var": 4.0, "count": 10.0}}), net


def test_round_trip(tmp_path):
    p, net = _save(tmp_path / "a.pt")
    ck = load_checkpoint(p)
    assert ck["schema_version"] == SCHEMA_VERSION and ck["library_version"] == marl_restore.__version__
    assert ck["update"] == 7 and ck["best_metric"] == -1.5 and ck["feeders"] == ["ieee13"]
    assert ck["train_config"]["crews"] == [3] and ck["model_config"] == net.config()
    assert ck["extra"]["value_norm"]["var"] == 4.0
    assert "state" in ck["optimizer"]
    back = load_model(p)
    for k, v in net.state_dict().items():
        assert torch.equal(v, back.state_dict()[k])
    assert not back.training


def test_atomic_write_keeps_old_file_on_failure(tmp_path, monkeypatch):
    p, _ = _save(tmp_path / "a.pt", update=1)

    def boom(obj, fh, *a, **k):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(ckmod.torch, "save", boom)
    with pytest.raises(OSError, match="disk full"):
        _save(tmp_path / "a.pt", update=2)
    monkeypatch.undo()
    assert load_checkpoint(p)["update"] == 1
    assert sorted(os.listdir(tmp_path)) == ["a.pt"]  # no temp file left behind


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "nope.pt")


@pytest.mark.parametrize("content", [b"not a checkpoint at all", b""])
def test_corrupt_file(tmp_path, content):
    p = tmp_path / "bad.pt"
    p.write_bytes(content)
    with pytest.raises(CheckpointError, match=r"bad\.pt: cannot be read as a checkpoint \("):
        load_checkpoint(p)


def test_truncated_file(tmp_path):
    p, _ = _save(tmp_path / "a.pt")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="cannot be read as a checkpoint"):
        load_checkpoint(p)


class Evil:  # an arbitrary pickled object: weights_only=True must refuse it
    def __reduce__(self):
        return (print, ("executed",))


def test_weights_only_refuses_arbitrary_objects(tmp_path, capsys):
    p = tmp_path / "evil.pt"
    torch.save({"schema_version": SCHEMA_VERSION, "x": Evil()}, p)
    with pytest.raises(CheckpointError, match="cannot be read as a checkpoint"):
        load_checkpoint(p)
    assert "executed" not in capsys.readouterr().out


def test_wrong_schema_and_missing_keys(tmp_path):
    p, _ = _save(tmp_path / "a.pt")
    ck = torch.load(p, weights_only=True)
    ck["schema_version"] = 99
    torch.save(ck, tmp_path / "v99.pt")
    with pytest.raises(CheckpointError, match="schema_version 99 is not supported"):
        load_checkpoint(tmp_path / "v99.pt")
    ck["schema_version"] = SCHEMA_VERSION
    del ck["state_dict"]
    torch.save(ck, tmp_path / "nostate.pt")
    with pytest.raises(CheckpointError, match="lacks key.*state_dict"):
        load_checkpoint(tmp_path / "nostate.pt")
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(CheckpointError, match="expected a dict"):
        load_checkpoint(tmp_path / "list.pt")


def test_old_schema_and_other_feature_layout_are_refused(tmp_path):
    p, _ = _save(tmp_path / "a.pt")
    ck = torch.load(p, weights_only=True)
    old = dict(ck, schema_version=1, library_version="0.1.0")
    del old["features"]
    torch.save(old, tmp_path / "v1.pt")
    with pytest.raises(CheckpointError, match="schema_version 1 was written by marl_restore 0.1.0.*retrain"):
        load_checkpoint(tmp_path / "v1.pt")
    ck["features"]["switch"] = ck["features"]["switch"][:4]
    torch.save(ck, tmp_path / "features.pt")
    with pytest.raises(CheckpointError, match="observation block 'switch'.*gain_mw"):
        load_checkpoint(tmp_path / "features.pt")


def test_a_checkpoint_without_the_added_features_loads_with_zero_weights_on_them(tmp_path):
    """A checkpoint trained before ``section_gain_restored_mw`` (component block) and
    ``gain_restored_mw`` (switch block) were appended: zero input columns are inserted where the
    blocks enter the network, so it computes what it did."""
    from marl_restore.envs.observation import FEATURES
    from marl_restore.models import GraphBuilder
    from tests.models.test_models import K, tiny_edges, tiny_obs

    net = _net()
    c_col = FEATURES["component"].index("section_gain_restored_mw")
    s_col = FEATURES["switch"].index("gain_restored_mw")
    cols = {"encoder.inp.component.weight": (c_col, ckmod.N_COMP_FEAT + s_col),
            "actor.targets.switch.lin_pair.weight": (s_col,)}
    with torch.no_grad():  # the network as the old one was: nothing read from the new columns
        for key, at in cols.items():
            net.state_dict()[key][:, list(at)] = 0.0
    p, _ = _save(tmp_path / "new.pt", net)
    ck = torch.load(p, weights_only=True)
    ck["features"]["component"] = ck["features"]["component"][:c_col]
    ck["features"]["switch"] = ck["features"]["switch"][:s_col]
    for key, at in cols.items():
        keep = [i for i in range(ck["state_dict"][key].shape[1]) if i not in at]
        ck["state_dict"][key] = ck["state_dict"][key][:, keep]
    torch.save(ck, tmp_path / "old.pt")
    back = load_checkpoint(tmp_path / "old.pt")
    assert back["features"] == ckmod.feature_layout() and back["optimizer"] is None
    assert back["extra"]["migrated_features"] == {"component": ["section_gain_restored_mw"],
                                                  "switch": ["gain_restored_mw"]}
    old = load_model(tmp_path / "old.pt")
    for k, v in net.state_dict().items():
        assert torch.equal(v, old.state_dict()[k]), k
    # whatever the new columns hold, the migrated network's logits are the same
    b = GraphBuilder(tiny_edges(), K)
    obs = tiny_obs()
    with torch.no_grad():
        a = old(b.build(obs, 0), old.initial_state(1)).logits
        obs["observation"]["switch"][:, s_col] = 7.0
        obs["observation"]["component"][:, c_col] = -3.0
        assert torch.equal(a, old(b.build(obs, 0), old.initial_state(1)).logits)
    # without the input weight to extend, it is refused in one line
    del ck["state_dict"]["actor.targets.switch.lin_pair.weight"]
    torch.save(ck, tmp_path / "broken.pt")
    with pytest.raises(CheckpointError, match="no input weight actor.targets.switch.lin_pair.weight"):
        load_checkpoint(tmp_path / "broken.pt")


def test_state_dict_not_matching_model(tmp_path):
    p, _ = _save(tmp_path / "a.pt")
    ck = torch.load(p, weights_only=True)
    ck["model_config"]["hidden"] = 16  # weights are for hidden=8
    torch.save(ck, tmp_path / "mismatch.pt")
    with pytest.raises(CheckpointError, match="state_dict does not match"):
        load_model(tmp_path / "mismatch.pt")
    ck["model_config"] = {"hidden": 8, "bogus": 1}
    torch.save(ck, tmp_path / "badcfg.pt")
    with pytest.raises(CheckpointError, match="model_config"):
        load_model(tmp_path / "badcfg.pt")
