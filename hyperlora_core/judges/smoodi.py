"""SMooDi's published style-classifier checkpoint → :class:`~hyperlora_core.judges.classifier.StyleClassifier`.

Reads SMooDi's ``torch.save`` state dict (``weights_only=True``: never unpickled freely) and maps its keys
onto our module by the table ``SMOODI_KEY_MAP``; :func:`smoodi_state_dict` is the inverse, used to check
the map against a round trip (docs/real_data.md).
"""
from __future__ import annotations

import dataclasses
import os
from typing import Any, Mapping

import torch

from ..errors import InputError
from ..models.checkpoint import check_state, load_state_dict_strict, read_torch_checkpoint
from .classifier import StyleClassifier, StyleClassifierConfig

__all__ = ["SMOODI_KEY_MAP", "SMOODI_UNUSED_KEYS", "smoodi_state_dict", "load_smoodi_classifier"]

# SMooDi key -> ours (confirmed: module attribute names of StyleClassification; the encoder keys are
# those of its TransformerEncoder/TransformerEncoderLayer, which coincide with torch's).
SMOODI_KEY_MAP: dict[str, str] = {
    "skel_embedding.weight": "frame_embed.weight",      # (256, 263)
    "skel_embedding.bias": "frame_embed.bias",          # (256,)
    "global_motion_token": "global_tokens",             # (2, 256)
    "query_pos.pe": "pos_embed",                         # (500, 1, 256) -> (500, 256), assumed from MLD
    "classifier.weight": "head.weight",                 # (C, 256)
    "classifier.bias": "head.bias",                     # (C,)
}
# Built in SMooDi's __init__ but never used by its classification forward: checked for shape, dropped.
# mem_pos is a second position table (assumed (500, 1, 256) like query_pos); classification_layers is
# conv_layer(5, 256, C) = Sequential(ReplicationPad1d, Conv1d), so only index 1 holds weights.
SMOODI_UNUSED_KEYS = ("mem_pos.pe", "classification_layers.1.weight", "classification_layers.1.bias")
_ENCODER = "encoder."


def smoodi_state_dict(model: StyleClassifier) -> dict[str, torch.Tensor]:
    """``model``'s weights in SMooDi's layout (the inverse of the loader), so SMooDi's strict
    ``load_state_dict`` accepts them: the unused keys get a copy of the positions (``mem_pos``) and
    zeros (``classification_layers``)."""
    if model.cfg.position != "learned":
        raise InputError("model", "SMooDi's classifier uses learned positions", field="position",
                         expected="'learned'", found=repr(model.cfg.position))
    ours = {k: v.detach().clone() for k, v in model.state_dict().items()}
    inverse = {v: k for k, v in SMOODI_KEY_MAP.items()}
    out = {}
    for k, v in ours.items():
        if k in inverse:
            out[inverse[k]] = v.unsqueeze(1) if k == "pos_embed" else v
        else:
            out[k] = v  # encoder.layers.<i>.* and encoder.norm.* keep their names
    c, w = model.cfg.num_classes, model.cfg.width
    out["mem_pos.pe"] = out["query_pos.pe"].clone()
    out["classification_layers.1.weight"] = torch.zeros(c, w, 5)
    out["classification_layers.1.bias"] = torch.zeros(c)
    return out


def _unwrap(obj: Any, source: str) -> dict[str, torch.Tensor]:
    # SMooDi saves a bare state dict (train_style_classification.py: torch.save(model.state_dict(), ...));
    # a {"state_dict": ...} / {"model_state_dict": ...} wrapper, as some forks write, is accepted too.
    if isinstance(obj, Mapping):
        for key in ("state_dict", "model_state_dict"):
            if isinstance(obj.get(key), Mapping):
                obj = obj[key]
                break
    if not isinstance(obj, Mapping) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                               for k, v in obj.items()):
        raise InputError(source, "not a state dict", expected="a mapping of name -> tensor (torch.save of "
                         "StyleClassification.state_dict())", found=type(obj).__name__)
    return dict(obj)


def load_smoodi_classifier(path: str | os.PathLike, num_classes: int | None = 100,
                           cfg: StyleClassifierConfig | None = None) -> StyleClassifier:
    """Build a classifier with SMooDi's sizes and load SMooDi's checkpoint strictly (eval mode).

    ``num_classes`` is 100 for SMooDi's full-100STYLE classifier and 47 for its filtered one
    (``mld.py``: ``nclass = 47`` when ``is_test``); None reads it from ``classifier.weight``. Every key
    must be mapped or one of ``SMOODI_UNUSED_KEYS``; a missing or unexpected key or a wrong shape is an
    :class:`InputError` naming the key, the expected and the found shape. The file never unpickles
    code (``torch.load(weights_only=True)``). The caller supplies the Mean/Std SMooDi normalised with.
    """
    src = str(path)
    state = _unwrap(read_torch_checkpoint(path), src)
    if num_classes is None:
        w = state.get("classifier.weight")
        if w is None or w.ndim != 2:
            raise InputError(src, "cannot infer the number of classes", field="classifier.weight",
                             expected="a (C, 256) tensor", found="none" if w is None else str(tuple(w.shape)))
        num_classes = int(w.shape[0])
    cfg = dataclasses.replace(cfg or StyleClassifierConfig(), num_classes=num_classes)
    model = StyleClassifier(cfg)
    check_state(smoodi_state_dict(model), state, src, "SMooDi style classifier")
    ours = {}
    for k, v in state.items():
        if k in SMOODI_UNUSED_KEYS:
            continue
        name = SMOODI_KEY_MAP.get(k, k)
        ours[name] = v.squeeze(1) if k == "query_pos.pe" else v
    return load_state_dict_strict(model, ours, src).eval()
