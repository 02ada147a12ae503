"""StylePrototypes (models/prototypes.py): each trained style's place in f_θ's embedding and the leave-one-out
threshold that says how far a new clip of a trained style falls; saved with the bundle and hashed only when present."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.models.bundle import ModelBundle
from hyperlora_core.models.config import ModelConfig
from hyperlora_core.models.prototypes import StylePrototypes


def _clusters(seed: int = 0, per: int = 8, spread: float = 0.1):
    """Two tight clusters of unit-ish vectors around orthogonal axes of R^4, and their labels."""
    rng = np.random.default_rng(seed)
    a = np.array([1.0, 0, 0, 0]) + spread * rng.standard_normal((per, 4))
    b = np.array([0, 1.0, 0, 0]) + spread * rng.standard_normal((per, 4))
    return np.concatenate([a, b]), ["A"] * per + ["B"] * per


def test_the_prototype_is_the_normalised_mean_of_unit_embeddings_and_the_threshold_a_leave_one_out_quantile():
    emb, labels = _clusters()
    p = StylePrototypes.from_embeddings(emb, labels, quantile=0.0)
    unit = emb / np.linalg.norm(emb, axis=1, keepdims=True)
    want_a = unit[:8].mean(0) / np.linalg.norm(unit[:8].mean(0))
    np.testing.assert_allclose(p.vectors[p.names.index("A")].numpy(), want_a, atol=1e-6)
    # quantile 0: the smallest, over clips, of the best cosine with its own style's prototype made without it
    loo = []
    for i in range(16):
        own = [j for j in range(16) if labels[j] == labels[i] and j != i]
        other = [j for j in range(16) if labels[j] != labels[i]]
        protos = [unit[own].mean(0), unit[other].mean(0)]
        loo.append(max(float(unit[i] @ (q / np.linalg.norm(q))) for q in protos))
    assert p.threshold == pytest.approx(min(loo), abs=1e-9)
    # leave-one-out is lower than in-sample: a clip counted in its own prototype would set the bar too high
    assert p.threshold < float(p.nearest(torch.as_tensor(emb, dtype=torch.float32))[1].min()) + 1e-6
    assert StylePrototypes.from_embeddings(emb, labels, quantile=0.5).threshold > p.threshold


def test_a_clip_of_a_trained_style_is_inside_and_a_new_direction_is_not():
    emb, labels = _clusters()
    p = StylePrototypes.from_embeddings(emb, labels)
    new_a = torch.tensor([[1.0, 0.02, -0.03, 0.01]])
    between = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    elsewhere = torch.tensor([[0.0, 0.0, 1.0, 0.0]])
    which, cos = p.nearest(torch.cat([new_a, between, elsewhere]))
    assert p.names[int(which[0])] == "A"
    assert p.inside(torch.cat([new_a, between, elsewhere])).tolist() == [True, False, False]
    # the scale of an embedding does not matter, its direction does
    assert p.inside(new_a * 7.0).tolist() == [True]


def test_a_style_with_one_clip_has_a_prototype_but_adds_nothing_to_the_threshold():
    emb, labels = _clusters(per=4)
    emb = np.concatenate([emb, [[0, 0, 1.0, 0]]])
    p = StylePrototypes.from_embeddings(emb, labels + ["C"], quantile=0.0)
    assert p.names == ("A", "B", "C")
    # C's one clip has no other clip to be new against, so the threshold is A's and B's alone
    assert p.threshold == StylePrototypes.from_embeddings(emb[:-1], labels, quantile=0.0).threshold
    assert p.inside(torch.tensor([[0, 0, 1.0, 0]])).tolist() == [True]
    with pytest.raises(ValueError, match="at least two clips"):
        StylePrototypes.from_embeddings(np.eye(3), ["A", "B", "C"])


@pytest.mark.parametrize("kwargs,match", [
    (dict(names=("A", "B"), vectors=torch.ones(1, 4)), "vectors"),
    (dict(names=("A", "A"), vectors=torch.ones(2, 4)), "twice"),
    (dict(names=("A",), vectors=torch.ones(1, 4), threshold=1.5), "threshold"),
])
def test_inconsistent_prototypes_are_refused(kwargs, match):
    args = dict(threshold=0.9, quantile=0.05) | kwargs
    with pytest.raises(ValueError, match=match):
        StylePrototypes(**args)


def test_they_travel_with_the_bundle_and_change_its_hash_only_when_present(tmp_path):
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=2).eval()
    plain = bundle.save(tmp_path / "plain")
    assert not (tmp_path / "plain" / "style_prototypes.safetensors").exists()
    assert ModelBundle.load(tmp_path / "plain").style_prototypes is None
    emb, labels = _clusters()
    s = bundle.config.style_encoder.style_dim
    bundle.style_prototypes = StylePrototypes.from_embeddings(np.pad(emb, ((0, 0), (0, s - 4))), labels)
    with_them = bundle.save(tmp_path / "with")
    assert with_them != plain and with_them == bundle.content_hash()
    back = ModelBundle.load(tmp_path / "with")
    assert back.content_hash() == with_them
    assert back.style_prototypes.names == ("A", "B")
    assert torch.equal(back.style_prototypes.vectors, bundle.style_prototypes.vectors)
    assert back.style_prototypes.threshold == bundle.style_prototypes.threshold
    for name in ("vae", "denoiser", "style_encoder", "hyperlora", "normalization"):  # the weights' bytes are the same
        assert (tmp_path / "plain" / f"{name}.safetensors").read_bytes() == \
            (tmp_path / "with" / f"{name}.safetensors").read_bytes()


def test_changed_or_missing_prototypes_are_refused_naming_the_file(tmp_path):
    bundle = ModelBundle.create(ModelConfig.embedded(), seed=2).eval()
    emb, labels = _clusters()
    s = bundle.config.style_encoder.style_dim
    bundle.style_prototypes = StylePrototypes.from_embeddings(np.pad(emb, ((0, 0), (0, s - 4))), labels)
    bundle.save(tmp_path)
    other = StylePrototypes(("A",), torch.ones(1, s) / s ** 0.5, 0.5, 0.05)
    other.save(tmp_path)  # a consistent pair of files, but not the one the bundle recorded
    with pytest.raises(InputError, match="style_prototypes.safetensors") as exc:
        ModelBundle.load(tmp_path)
    assert "changed" in str(exc.value)
    (tmp_path / "style_prototypes.safetensors").unlink()
    with pytest.raises(InputError, match="style_prototypes"):
        ModelBundle.load(tmp_path)


def test_unreadable_names_are_refused_naming_the_field(tmp_path):
    p = StylePrototypes(("A",), torch.ones(1, 4) / 2, 0.5, 0.05)
    p.save(tmp_path)
    meta = tmp_path / "style_prototypes.json"
    doc = json.loads(meta.read_text())
    doc["names"] = "A"
    meta.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="names"):
        StylePrototypes.load(tmp_path)
