"""T2M evaluation statistics against hand-computed and closed-form cases."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hyperlora_core.errors import InputError
from hyperlora_core.eval import metrics as M


def _rotation(d: int, seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(d, d)))
    return q


def test_fid_of_identical_sets_is_zero():
    emb = np.random.default_rng(0).normal(size=(200, 8))
    assert abs(M.fid_from_embeddings(emb, emb.copy())) < 1e-6


def test_fid_of_identical_rank_deficient_sets_is_zero_and_finite():
    # fewer samples than dimensions: singular covariances, the case T2M's eps retry exists for
    emb = np.random.default_rng(1).normal(size=(5, 12))
    value = M.fid_from_embeddings(emb, emb)
    assert math.isfinite(value) and abs(value) < 1e-4


def test_fid_matches_the_closed_form_for_known_gaussians():
    # covariances sharing eigenvectors commute, so Tr(S1 + S2 - 2 sqrt(S1 S2)) = sum (sqrt a - sqrt b)^2
    a, b = np.array([1.0, 2.0, 0.5, 4.0]), np.array([3.0, 0.2, 0.5, 1.0])
    r = _rotation(4, 2)
    mu1, mu2 = np.array([0.0, 1.0, -1.0, 2.0]), np.array([1.0, 1.0, 0.0, 0.0])
    expected = float(((mu1 - mu2) ** 2).sum() + ((np.sqrt(a) - np.sqrt(b)) ** 2).sum())
    got = M.fid(mu1, r @ np.diag(a) @ r.T, mu2, r @ np.diag(b) @ r.T)
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert M.fid(mu1, np.eye(4), mu1, np.eye(4)) == pytest.approx(0.0, abs=1e-12)


def test_fid_matches_the_closed_form_for_non_commuting_covariances():
    # Tr(sqrt(S1 S2)) = Tr(sqrt(S1^1/2 S2 S1^1/2)), a symmetric PSD square root computed here by eigh alone
    rng = np.random.default_rng(5)
    a1, a2 = rng.normal(size=(4, 4)), rng.normal(size=(4, 4))
    s1, s2 = a1 @ a1.T + 0.1 * np.eye(4), a2 @ a2.T + 0.1 * np.eye(4)
    assert not np.allclose(s1 @ s2, s2 @ s1), "the case the commuting test cannot see"

    def psd_sqrt(m):
        w, v = np.linalg.eigh(m)
        return v @ np.diag(np.sqrt(np.clip(w, 0, None))) @ v.T

    r1 = psd_sqrt(s1)
    mu1, mu2 = np.array([0.5, -1.0, 2.0, 0.0]), np.zeros(4)
    expected = float(((mu1 - mu2) ** 2).sum() + np.trace(s1 + s2 - 2 * psd_sqrt(r1 @ s2 @ r1)))
    assert M.fid(mu1, s1, mu2, s2) == pytest.approx(expected, rel=1e-8)
    assert M.fid(mu2, s2, mu1, s1) == pytest.approx(expected, rel=1e-8), "symmetric in its two sets"


def test_fid_from_samples_approaches_the_closed_form():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(40000, 3)) * np.sqrt([1.0, 2.0, 0.5])
    y = rng.normal(size=(40000, 3)) * np.sqrt([2.0, 2.0, 1.0]) + [1.0, 0.0, 0.0]
    expected = 1.0 + (1 - math.sqrt(2)) ** 2 + 0.0 + (math.sqrt(0.5) - 1) ** 2
    assert M.fid_from_embeddings(x, y) == pytest.approx(expected, abs=0.05)


def test_activation_stats_are_the_unbiased_mean_and_covariance():
    emb = np.array([[0.0, 0.0], [2.0, 2.0]])
    mu, cov = M.activation_stats(emb)
    np.testing.assert_allclose(mu, [1.0, 1.0])
    np.testing.assert_allclose(cov, [[2.0, 2.0], [2.0, 2.0]])


def test_r_precision_of_a_perfect_encoder_is_one():
    text = np.random.default_rng(4).normal(size=(64, 16))
    np.testing.assert_allclose(M.r_precision(text, text.copy()), [1.0, 1.0, 1.0])


def test_r_precision_of_a_reversed_encoder_is_below_one():
    text = np.random.default_rng(5).normal(size=(64, 16))
    r = M.r_precision(text, text[::-1])
    assert r.shape == (3,) and r[0] < 0.2 and r[2] < 1.0
    assert np.all(np.diff(r) >= 0)  # top-k is cumulative


def test_r_precision_hand_case_and_matching_score():
    text = np.array([[0.0], [1.0], [2.0], [3.0]])
    motion = np.array([[0.0], [2.1], [0.9], [3.0]])
    # text 0 and 3 find their own motion first; texts 1 and 2 find it third
    np.testing.assert_allclose(M.r_precision(text, motion, batch_size=4, top_k=3), [0.5, 0.5, 1.0])
    assert M.matching_score(text, motion) == pytest.approx((0 + 1.1 + 1.1 + 0) / 4)


def test_r_precision_drops_the_remainder_batch():
    rng = np.random.default_rng(6)
    text = rng.normal(size=(40, 8))
    motion = text.copy()
    motion[32:] = rng.normal(size=(8, 8))  # only the dropped tail is wrong
    np.testing.assert_allclose(M.r_precision(text, motion), [1.0, 1.0, 1.0])
    with pytest.raises(InputError, match="full batch"):
        M.r_precision(text[:20], motion[:20])


def test_euclidean_distance_matrix_hand_case():
    d = M.euclidean_distance_matrix([[0.0, 0.0], [3.0, 4.0]], [[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]])
    np.testing.assert_allclose(d, [[0, 5, 10], [5, 0, 5]], atol=1e-12)


def test_diversity_of_identical_vectors_is_zero_and_seeded():
    assert M.diversity(np.ones((300, 4))) == 0.0
    emb = np.random.default_rng(7).normal(size=(400, 4))
    a = M.diversity(emb, rng=np.random.default_rng(1))
    assert a == M.diversity(emb, rng=np.random.default_rng(1)) and a > 0
    with pytest.raises(InputError, match="pairs"):
        M.diversity(emb[:100])


def test_topk_accuracy_hand_case():
    scores = np.array([[0.1, 0.5, 0.4], [0.3, 0.3, 0.4], [0.9, 0.05, 0.05]])
    # ranks of the labels: row 0 first, row 1 third (tie 0 before 1), row 2 third (tie 1 before 2)
    acc = M.topk_accuracy(scores, np.array([1, 1, 2]), ks=(1, 2, 3, 5))
    assert acc == pytest.approx({"top1": 1 / 3, "top2": 1 / 3, "top3": 1.0, "top5": 1.0})
    with pytest.raises(InputError, match="label"):
        M.topk_accuracy(scores, np.array([0, 1, 3]))


def test_mean_confidence_interval():
    mean, conf = M.mean_confidence_interval([1.0, 2.0, 3.0])
    assert mean == pytest.approx(2.0) and conf == pytest.approx(1.96 * math.sqrt(2 / 3) / math.sqrt(3))
    mean, conf = M.mean_confidence_interval([[1.0, 0.0], [3.0, 0.0]])
    np.testing.assert_allclose(mean, [2.0, 0.0])
    np.testing.assert_allclose(conf, [1.96 / math.sqrt(2), 0.0])


def test_bad_inputs_name_the_argument():
    with pytest.raises(InputError, match="motion_emb"):
        M.matching_score(np.zeros((4, 3)), np.zeros((5, 3)))
    with pytest.raises(InputError, match="NaN"):
        M.fid_from_embeddings(np.full((4, 2), np.nan), np.zeros((4, 2)))
    with pytest.raises(InputError, match="mu2"):
        M.fid(np.zeros(3), np.eye(3), np.zeros(2), np.eye(3))
