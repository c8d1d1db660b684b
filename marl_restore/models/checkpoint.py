"""Checkpoints: one ``torch.save`` dict of builtins and tensors, written atomically, loaded with
``torch.load(weights_only=True)`` and refused clearly when incompatible.

Schema (``SCHEMA_VERSION`` 2): ``schema_version``, ``library_version``, ``model_config``,
``train_config`` (plain dict), ``feeders`` (list), ``update``, ``best_metric``, ``state_dict``,
``optimizer`` (state dict or None), ``extra`` (dict of builtins/tensors, e.g. value-normaliser
statistics) and ``features``: the observation feature names per block the network was trained on
(:data:`marl_restore.envs.observation.FEATURES`); a checkpoint whose features differ from this
library's is refused, naming the block, unless it only lacks features appended since
(:data:`ADDED_FEATURES`): those get zero input weights, so the network computes what it did. Schema 1 (library 0.1.0) predates the switch-gain
features and cannot be loaded.
"""

from __future__ import annotations

from pathlib import Path

import torch

from .. import __version__
from .._atomic import atomic_open
from ..envs.observation import FEATURES
from .graph import N_COMP_FEAT
from .policy_net import CRITICS, ENCODERS, MEMORIES, RestorationPolicyNet

__all__ = ["CANDIDATES", "SCHEMA_VERSION", "CheckpointError", "save_checkpoint", "load_checkpoint", "load_model",
           "model_from_checkpoint", "feature_layout", "ADDED_FEATURES"]

SCHEMA_VERSION = 2
#: a training run folder's subfolder of validated weights, one ``update_NNNN.pt`` per validation
CANDIDATES = "candidates"
REQUIRED_KEYS = ("schema_version", "library_version", "model_config", "train_config", "feeders", "update",
                 "best_metric", "state_dict", "optimizer", "extra", "features")


def feature_layout() -> dict[str, list[str]]:
    """This library's observation feature names per block (stored in every checkpoint)."""
    return {k: list(v) for k, v in FEATURES.items()}


class CheckpointError(ValueError):
    """A file that is not a usable marl_restore checkpoint (the message says why)."""


def save_checkpoint(path, model: RestorationPolicyNet, optimizer: torch.optim.Optimizer | None, cfg, update: int,
                    best_metric: float | None, extra: dict | None = None) -> Path:
    """Write a checkpoint atomically (temp file in the same folder, then ``os.replace``).

    Args:
        cfg: a training config with ``to_dict()`` (:class:`~marl_restore.train.TrainConfig`) or a dict.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tcfg = cfg.to_dict() if hasattr(cfg, "to_dict") else dict(cfg or {})
    payload = {
        "schema_version": SCHEMA_VERSION,
        "library_version": __version__,
        "model_config": dict(model.config()),
        "train_config": tcfg,
        "feeders": [str(f) for f in tcfg.get("feeders", [])],
        "update": int(update),
        "best_metric": None if best_metric is None else float(best_metric),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "extra": dict(extra or {}),
        "features": feature_layout(),
    }
    with atomic_open(path, "wb") as fh:
        torch.save(payload, fh)
    return path


def load_checkpoint(path) -> dict:
    """Read and check a checkpoint (``weights_only=True``, on the CPU).

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: unreadable / not a torch file, wrong schema version or missing keys.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint file")
    try:
        ck = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises several types for corrupt / foreign files
        raise CheckpointError(f"{path}: cannot be read as a checkpoint ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''})") from exc
    if not isinstance(ck, dict):
        raise CheckpointError(f"{path}: cannot be read as a checkpoint (holds a {type(ck).__name__}, "
                              "expected a dict)")
    version = ck.get("schema_version")
    if version == 1:
        raise CheckpointError(f"{path}: checkpoint schema_version 1 was written by marl_restore "
                              f"{ck.get('library_version', '0.1.x')}, before the switch-gain observation features; "
                              f"this is marl_restore {__version__} (schema_version {SCHEMA_VERSION}): retrain the policy")
    if version != SCHEMA_VERSION:
        raise CheckpointError(f"{path}: checkpoint schema_version {version!r} is not supported (this is "
                              f"marl_restore {__version__}, which reads schema_version {SCHEMA_VERSION})")
    missing = [k for k in REQUIRED_KEYS if k not in ck]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks key(s) {', '.join(missing)}")
    here = feature_layout()
    theirs = ck["features"] if isinstance(ck["features"], dict) else {}
    added = {}
    for block in sorted(set(here) | set(theirs)):
        mine, old = here.get(block, []), list(theirs.get(block, []))
        if old == mine:
            continue
        tail = mine[len(old):]
        if block in ADDED_FEATURES and mine[:len(old)] == old and tail and set(tail) <= set(ADDED_FEATURES[block]):
            added[block] = (len(old), len(tail))
            continue
        raise CheckpointError(f"{path}: trained on observation block {block!r} with features "
                              f"{old}, but this library builds {mine}; retrain the policy with this version")
    if added:
        _migrate(ck, added, path)
    return ck


#: observation features appended to a block since schema 2 was introduced: a checkpoint trained
#: without them loads with zero input weights on them (the same network function), and
#: fine-tuning can learn to use them
ADDED_FEATURES = {"component": ("section_gain_restored_mw",), "switch": ("gain_restored_mw",)}
#: where each block's features enter the network: (state_dict key of an input weight, the column
#: of the block's first feature in that input)
#: (in the order the blocks sit in those inputs: a block's columns are inserted before the next one's)
_BLOCK_INPUTS = {"component": (("encoder.inp.component.weight", 0),),
                 "switch": (("encoder.inp.component.weight", N_COMP_FEAT), ("actor.targets.switch.lin_pair.weight", 0))}


def _migrate(ck: dict, added: dict, path) -> None:
    """Insert zero input columns for features appended since the checkpoint was written (in place).
    The optimizer state no longer matches the shapes and is dropped."""
    sd = ck["state_dict"]
    if not isinstance(sd, dict):
        raise CheckpointError(f"{path}: state_dict must be a dict, not {type(sd).__name__}")
    for block in (b for b in _BLOCK_INPUTS if b in added):
        n_old, n_new = added[block]
        for key, first in _BLOCK_INPUTS[block]:
            w = sd.get(key)
            if not isinstance(w, torch.Tensor) or w.dim() != 2 or w.shape[1] < first + n_old:
                raise CheckpointError(f"{path}: state_dict has no input weight {key} to extend with the "
                                      f"{block} feature(s) added since it was trained")
            at = first + n_old
            sd[key] = torch.cat([w[:, :at], w.new_zeros(w.shape[0], n_new), w[:, at:]], dim=1)
    ck["optimizer"] = None
    ck["extra"] = {**dict(ck.get("extra") or {}),
                   "migrated_features": {b: list(feature_layout()[b][n:]) for b, (n, _) in added.items()}}
    ck["features"] = feature_layout()


#: bounds on a checkpoint's model_config, checked before the network is built (a forged config must not
#: allocate gigabytes)
MODEL_BOUNDS = {"hidden": (1, 4096), "layers": (1, 16), "gru_hidden": (1, 4096), "heads": (1, 16)}


def _check_model_config(mc, path) -> None:
    if not isinstance(mc, dict):
        raise CheckpointError(f"{path}: model_config must be a dict, not {type(mc).__name__}")
    for key, (lo, hi) in MODEL_BOUNDS.items():
        v = mc.get(key, lo)
        if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
            raise CheckpointError(f"{path}: model_config {key} = {v!r} is outside [{lo}, {hi}]")
    for key, allowed in (("conv", ("sage", "gatv2")), ("encoder", ENCODERS), ("memory", MEMORIES),
                         ("critic", tuple(CRITICS))):
        if key in mc and mc[key] not in allowed:
            raise CheckpointError(f"{path}: model_config {key} = {mc[key]!r} is not one of {', '.join(allowed)}")


def model_from_checkpoint(ck: dict, path="checkpoint") -> RestorationPolicyNet:
    """Build the network of a loaded checkpoint and load its weights (strictly)."""
    _check_model_config(ck.get("model_config"), path)
    try:
        model = RestorationPolicyNet.from_config(ck["model_config"])
    except TypeError as exc:
        raise CheckpointError(f"{path}: model_config {ck['model_config']!r} does not fit RestorationPolicyNet "
                              f"({exc})") from exc
    try:
        model.load_state_dict(ck["state_dict"], strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()
        raise CheckpointError(f"{path}: state_dict does not match RestorationPolicyNet("
                              f"{ck['model_config']}): {' '.join(s.strip() for s in first[:3])}") from exc
    return model


def load_model(path) -> RestorationPolicyNet:
    """The trained network of a checkpoint, in eval mode."""
    return model_from_checkpoint(load_checkpoint(path), path).eval()
