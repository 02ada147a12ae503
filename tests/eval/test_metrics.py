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


def test_diversity_is_the_mean_distance_of_two_draws_without_replacement_from_the_given_rng():
    """T2M's calculate_diversity written out: two index sets of ``pairs``, each drawn without replacement."""
    emb = np.random.default_rng(7).normal(size=(12, 3))
    draw = np.random.default_rng(5)
    first, second = draw.choice(12, 10, replace=False), draw.choice(12, 10, replace=False)
    expected = float(np.mean([np.linalg.norm(emb[i] - emb[j]) for i, j in zip(first, second)]))
    assert M.diversity(emb, pairs=10, rng=np.random.default_rng(5)) == pytest.approx(expected, rel=1e-12)
    # the default draw is default_rng(0)'s, and one pair is a valid request (N = pairs is allowed too)
    draw = np.random.default_rng(0)
    first, second = draw.choice(12, 12, replace=False), draw.choice(12, 12, replace=False)
    expected = float(np.mean(np.linalg.norm(emb[first] - emb[second], axis=1)))
    assert M.diversity(emb, pairs=12) == pytest.approx(expected, rel=1e-12)
    draw = np.random.default_rng(3)
    i, j = draw.choice(12, 1, replace=False)[0], draw.choice(12, 1, replace=False)[0]
    assert M.diversity(emb, pairs=1, rng=np.random.default_rng(3)) == pytest.approx(float(np.linalg.norm(emb[i] - emb[j])))
    with pytest.raises(InputError) as err:
        M.diversity(np.zeros(5))
    assert err.value.source == "emb"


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
    # one repetition is a value without spread, not an error
    assert M.mean_confidence_interval([0.25]) == (0.25, 0.0)
    # float32 inputs are summed in float64: 1e8 + 1 - 1e8 would be 0 in float32
    mean, _ = M.mean_confidence_interval(np.array([1e8, 1.0, -1e8], dtype=np.float32))
    assert mean == pytest.approx(1.0 / 3.0, rel=1e-9)


def test_bad_inputs_name_the_argument():
    with pytest.raises(InputError, match="motion_emb"):
        M.matching_score(np.zeros((4, 3)), np.zeros((5, 3)))
    with pytest.raises(InputError, match="NaN"):
        M.fid_from_embeddings(np.full((4, 2), np.nan), np.zeros((4, 2)))
    with pytest.raises(InputError, match="mu2"):
        M.fid(np.zeros(3), np.eye(3), np.zeros(2), np.eye(3))


# ------------------------------------------------------------------ refusals and inputs mutation testing found unpinned

@pytest.mark.parametrize(("call", "message"), [
    (lambda: M.fid_from_embeddings(np.zeros(5), np.zeros((4, 2))),
     "a: embeddings must be a 2-D numeric array; expected shape (N, D); found shape (5,)"),
    (lambda: M.fid_from_embeddings("not numbers", np.zeros((4, 2))),
     "a: embeddings must be a 2-D numeric array; expected shape (N, D); found str"),
    (lambda: M.fid_from_embeddings(np.zeros((1, 2)), np.zeros((4, 2))),
     "a: too few embeddings; expected at least 2 rows and 1 column; found shape (1, 2)"),
    (lambda: M.fid_from_embeddings(np.zeros((4, 2)), np.zeros((4, 0))),
     "b: too few embeddings; expected at least 2 rows and 1 column; found shape (4, 0)"),
    (lambda: M.fid_from_embeddings(np.zeros((4, 2)), np.array([[0.0, np.inf]] * 3 + [[np.nan, 1.0]])),
     "b: embeddings contain NaN or inf; found 4 values"),
    (lambda: M.fid_from_embeddings(np.zeros((4, 3)), np.zeros((4, 2))),
     "b: embedding width differs from a's; expected 3 columns; found 2 columns"),
    (lambda: M.r_precision(np.zeros((4, 2)), np.zeros((3, 2)), batch_size=2),
     "motion_emb: text and motion embeddings must be matched pairs; expected 4 rows like text_emb; found 3 rows"),
    (lambda: M.r_precision(np.zeros((4, 2)), np.zeros((4, 2)), batch_size=5),
     "batch_size: R-Precision needs at least one full batch of matched pairs; expected 1 <= batch_size <= 4 "
     "(the number of pairs); found 5"),
    (lambda: M.r_precision(np.zeros((4, 2)), np.zeros((4, 2)), batch_size=2, top_k=3),
     "top_k: top_k out of range; expected 1..2; found 3"),
    (lambda: M.topk_accuracy(np.zeros((2, 3)), np.array([0.0, 1.0])),
     "labels: one integer label per row of scores; expected shape (2,) ints; found shape (2,) float64"),
    (lambda: M.topk_accuracy(np.zeros((2, 3)), np.array([0, -1])),
     "labels: label outside the score columns; expected 0..2; found -1"),
    (lambda: M.topk_accuracy(np.zeros((2, 3)), np.array([0, 1]), ks=(1, 0)),
     "ks: top-k values must be positive ints; found (1, 0)"),
    (lambda: M.topk_accuracy(np.zeros((2, 3)), np.array([0, 1]), ks=()), "ks: top-k values must be positive ints"),
    (lambda: M.mean_confidence_interval([1.0, np.nan]),
     "values: need one or more finite values, one per repetition; found shape (2,)"),
    (lambda: M.mean_confidence_interval(3.0), "values: need one or more finite values"),
    (lambda: M.diversity(np.zeros((5, 2)), pairs=0), "pairs: diversity needs at least as many embeddings as pairs; "
     "expected 1 <= pairs <= 5 (the number of embeddings); found 0"),
    # every refusal names the argument that was wrong, whichever of a function's arguments it is
    (lambda: M.euclidean_distance_matrix(np.zeros(3), np.zeros((2, 3))), "a: embeddings must be a 2-D numeric array"),
    (lambda: M.euclidean_distance_matrix(np.zeros((2, 3)), np.zeros(3)), "b: embeddings must be a 2-D numeric array"),
    (lambda: M.euclidean_distance_matrix(np.zeros((2, 3)), np.zeros((2, 2))),
     "b: embedding width differs from a's; expected 3 columns; found 2 columns"),
    (lambda: M.matching_score(np.zeros(3), np.zeros((2, 3))), "text_emb: embeddings must be a 2-D numeric array"),
    (lambda: M.matching_score(np.zeros((2, 3)), np.zeros(3)), "motion_emb: embeddings must be a 2-D numeric array"),
    (lambda: M.matching_score(np.zeros((2, 3)), np.zeros((2, 2))),
     "motion_emb: embedding width differs from text_emb's; expected 3 columns; found 2 columns"),
    (lambda: M.activation_stats(np.zeros((1, 3))), "emb: too few embeddings; expected at least 2 rows and 1 column; "
     "found shape (1, 3)"),
    (lambda: M.activation_stats(np.zeros(3)), "emb: embeddings must be a 2-D numeric array"),
    (lambda: M.diversity(np.zeros(3)), "emb: embeddings must be a 2-D numeric array"),
    (lambda: M.topk_accuracy(np.zeros(3), np.array([0])), "logits_or_probs: embeddings must be a 2-D numeric array"),
    (lambda: M.euclidean_distance_matrix(np.array([[np.inf, np.nan, 0.0]]), np.zeros((1, 3))),
     "a: embeddings contain NaN or inf; found 2 values"),
    (lambda: M.fid(np.zeros(2), np.eye(2), np.zeros(3), np.eye(2)), "mu2: Gaussian statistics of different sizes; "
     "expected shape (2,); found shape (3,)"),
    (lambda: M.fid(np.zeros(2), np.eye(3), np.zeros(2), np.eye(2)), "cov1: Gaussian statistics of different sizes; "
     "expected shape (2, 2); found shape (3, 3)"),
    (lambda: M.r_precision(np.zeros((4, 2)), np.zeros((4, 2)), batch_size=2.0),
     "batch_size: R-Precision needs at least one full batch"),
])
def test_each_refusal_names_the_argument_what_was_expected_and_what_was_found(call, message):
    with pytest.raises(InputError) as err:
        call()
    assert str(err.value).startswith(message), str(err.value)


def test_one_row_is_enough_where_no_covariance_is_taken():
    np.testing.assert_allclose(M.euclidean_distance_matrix([[3.0, 4.0]], [[0.0, 0.0]]), [[5.0]])
    assert M.matching_score([[3.0, 4.0]], [[0.0, 0.0]]) == 5.0


def test_r_precision_accepts_a_batch_of_one_and_top_k_from_1_to_the_batch():
    text = np.arange(6, dtype=np.float64)[:, None]
    motion = text + np.array([[0.0], [5.0], [0.0], [0.0], [0.0], [0.0]])  # pair 1's motion sits far away
    np.testing.assert_allclose(M.r_precision(text, motion, batch_size=1, top_k=1), [1.0])
    np.testing.assert_allclose(M.r_precision(text, motion, batch_size=6, top_k=1), [5 / 6])
    assert M.r_precision(text, motion, batch_size=6, top_k=6)[-1] == 1.0  # k = the batch: every text hits


def test_distance_ties_go_to_the_lower_index_in_batches_past_sixteen():
    """numpy's default sort is not stable past 16 elements: one smaller value among 20 ties (here at index 10)
    comes first either way, but the ties after it come back as 0, 2, 1, ... instead of 0, 1, 2, ..."""
    motion = np.zeros((21, 1))
    motion[10] = 1.0
    text = np.zeros((21, 1))
    text[1] = 1.0  # text 1's row: motion 10 at distance 0, every other one tied at 1, its own third
    # k=1: text 0; k=2: still text 0 only; k=3: texts 0, 1 (stable: 10, 0, 1) and 2 (its row: 0, 1, 2)
    np.testing.assert_allclose(M.r_precision(text, motion, batch_size=21, top_k=3), [1 / 21, 1 / 21, 3 / 21])
    scores = np.zeros((4, 21))
    scores[:, 10] = 1.0
    assert M.topk_accuracy(scores, np.ones(4, dtype=int), ks=(2, 3)) == {"top2": 0.0, "top3": 1.0}


@pytest.mark.filterwarnings("ignore:Matrix is singular")
def test_fid_computes_in_float64_and_retries_a_singular_product_with_the_offset():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(50, 5)), rng.normal(size=(60, 5)) + 0.2
    (mu1, c1), (mu2, c2) = M.activation_stats(a), M.activation_stats(b)
    args32 = [x.astype(np.float32) for x in (mu1, c1, mu2, c2)]
    assert M.fid(*args32) == M.fid(*[x.astype(np.float64) for x in args32])  # exactly: no float32 arithmetic
    # a nilpotent covariance product has no square root (scipy returns inf): T2M's 1e-6 offset is added to both
    from scipy import linalg

    n1, eye = np.array([[0.0, 1.0], [0.0, 0.0]]), np.eye(2)
    off = 1e-6 * eye
    expected = 2.0 - 2.0 * float(np.trace(linalg.sqrtm((n1 + off) @ (eye + off)).real))
    assert M.fid(np.zeros(2), n1, np.zeros(2), eye) == pytest.approx(expected, rel=1e-12)


def test_float32_embeddings_give_the_float64_result():
    rng = np.random.default_rng(11)
    a, b = rng.normal(size=(300, 6)), rng.normal(size=(250, 6)) + 0.3
    a32, b32 = a.astype(np.float32), b.astype(np.float32)
    assert M.fid_from_embeddings(a32, b32) == M.fid_from_embeddings(a32.astype(np.float64), b32.astype(np.float64))
    mu, cov = M.activation_stats(a32)
    assert mu.dtype == np.float64 and cov.dtype == np.float64
    assert M.fid(mu.astype(np.float32), cov.astype(np.float32), mu, cov) == pytest.approx(0.0, abs=1e-6)


def test_topk_counts_every_row_for_k_past_the_classes_and_breaks_ties_to_the_lower_index():
    scores = np.array([[0.2, 0.2, 0.6], [0.5, 0.5, 0.0]])
    # label 1: row 0 ranks it third (0.6, then the 0.2 tie goes to class 0), row 1 second (tie: class 0 first)
    assert M.topk_accuracy(scores, np.array([1, 1]), ks=(1, 2, 3, 7)) == {"top1": 0.0, "top2": 0.5, "top3": 1.0,
                                                                         "top7": 1.0}
    assert M.topk_accuracy(scores, np.array([0, 0]), ks=(1,)) == {"top1": 0.5}
    assert M.topk_accuracy(-scores, np.array([2, 2]), ks=(1,)) == {"top1": 0.5}, "logits work: only order counts"


def test_r_precision_counts_hits_at_each_k_over_full_batches_only():
    text = np.array([[0.0], [1.0], [2.0], [3.0], [100.0]])
    motion = np.array([[1.0], [0.0], [2.0], [3.1], [0.0]])  # pair 0 and 1 swapped; the 5th pair is dropped
    got = M.r_precision(text, motion, batch_size=4, top_k=2)
    np.testing.assert_allclose(got, [2 / 4, 4 / 4])
    assert M.matching_score(text[:4], motion[:4]) == pytest.approx((1 + 1 + 0 + 0.1) / 4)


def test_fid_refuses_mismatched_non_finite_or_non_psd_statistics_naming_them():
    with pytest.raises(InputError) as err:
        M.fid(np.zeros(2), np.eye(2), np.zeros(2), np.eye(3))
    assert str(err.value).startswith("cov2: Gaussian statistics of different sizes; expected shape (2, 2); "
                                     "found shape (3, 3)")
    with pytest.raises(InputError) as err:
        M.fid(np.array([0.0, np.nan]), np.eye(2), np.zeros(2), np.eye(2))
    assert str(err.value).startswith("mu1: statistics contain NaN or inf")
    with pytest.raises(InputError) as err:
        M.fid(np.zeros(2), np.diag([1.0, -1.0]), np.zeros(2), np.eye(2))  # not a covariance: a complex root
    assert str(err.value).startswith("cov1/cov2: matrix square root of the covariance product is complex; "
                                     "expected imaginary part <= 0.001; found 1")
