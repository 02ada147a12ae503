"""Embedding statistics of the T2M / HumanML3D text-to-motion evaluation (numpy and scipy only).

The protocol is the one of Guo et al., "Generating Diverse and Natural 3D Human Motions from Text"
(CVPR 2022, §5 and its ``utils/metrics.py``), which SALAD, SMooDi and HyperLoRA report (docs/design.md §6):

* **FID** -- Fréchet distance between Gaussians fitted to real and generated motion embeddings,
  ``|mu1 - mu2|^2 + Tr(S1 + S2 - 2 (S1 S2)^(1/2))`` (Heusel et al. 2017, eq. 6).
* **Diversity** -- mean Euclidean distance between ``pairs`` random pairs of embeddings.
* **R-Precision** -- in batches of 32 matched (text, motion) pairs, the motions are ranked by distance
  to each text; top-k counts a text whose own motion is among its k nearest.
* **MM Dist** (matching score) -- mean distance between a text embedding and its matched motion's.
* **Top-k accuracy** of a classifier (SRA, the style recognition accuracy, is its top-1).
* Papers report ``mean ± 1.96 std / sqrt(n)`` over ``n`` evaluation repetitions.

Every bad argument raises :class:`~hyperlora_core.errors.InputError` naming the argument.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy import linalg

from ..errors import InputError

__all__ = [
    "activation_stats", "fid", "fid_from_embeddings", "diversity", "euclidean_distance_matrix",
    "r_precision", "matching_score", "topk_accuracy", "mean_confidence_interval",
    "R_PRECISION_BATCH", "DIVERSITY_PAIRS",
]

R_PRECISION_BATCH = 32  # T2M ranks each text against the 31 other motions of its batch of 32
DIVERSITY_PAIRS = 300   # T2M's diversity_times for HumanML3D
_FID_EPS = 1e-6         # T2M's offset added to both covariances when their product is singular
_IMAG_ATOL = 1e-3       # T2M's tolerance on the imaginary part of the matrix square root


def _matrix(x, name: str, min_rows: int = 1) -> np.ndarray:
    """``x`` as a finite float64 ``(N, D)`` array with ``N >= min_rows``."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim != 2:
        raise InputError(name, "embeddings must be a 2-D numeric array", expected="shape (N, D)",
                         found=f"shape {np.shape(x)}" if arr is not None else type(x).__name__)
    if arr.shape[0] < min_rows or arr.shape[1] < 1:
        raise InputError(name, "too few embeddings", expected=f"at least {min_rows} rows and 1 column",
                         found=f"shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(name, "embeddings contain NaN or inf", found=f"{int((~np.isfinite(arr)).sum())} values")
    return arr


def _same_width(a: np.ndarray, b: np.ndarray, names: tuple[str, str]) -> None:
    if a.shape[1] != b.shape[1]:
        raise InputError(names[1], f"embedding width differs from {names[0]}'s", expected=f"{a.shape[1]} columns",
                         found=f"{b.shape[1]} columns")


def activation_stats(emb) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``(D,)`` and covariance ``(D, D)`` of ``(N, D)`` embeddings, as T2M's
    ``calculate_activation_statistics`` (``np.cov(rowvar=False)``, i.e. the unbiased N-1 estimate)."""
    arr = _matrix(emb, "emb", min_rows=2)  # one row has no covariance (np.cov would divide by zero)
    return arr.mean(axis=0), np.atleast_2d(np.cov(arr, rowvar=False))


def fid(mu1, cov1, mu2, cov2) -> float:
    """Fréchet distance between N(mu1, cov1) and N(mu2, cov2) (T2M ``calculate_frechet_distance``).

    ``sqrtm(cov1 @ cov2)`` is retried with ``1e-6 * I`` added to both covariances when the product is
    singular and the root comes back non-finite; a root whose diagonal has an imaginary part above
    1e-3 is an error (numerically meaningless input), otherwise its real part is used.
    """
    mu1, mu2 = np.atleast_1d(np.asarray(mu1, np.float64)), np.atleast_1d(np.asarray(mu2, np.float64))
    c1, c2 = np.atleast_2d(np.asarray(cov1, np.float64)), np.atleast_2d(np.asarray(cov2, np.float64))
    d = mu1.shape[0]
    for name, arr, shape in (("mu1", mu1, (d,)), ("mu2", mu2, (d,)), ("cov1", c1, (d, d)), ("cov2", c2, (d, d))):
        if arr.shape != shape:
            raise InputError(name, "Gaussian statistics of different sizes", expected=f"shape {shape}",
                             found=f"shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise InputError(name, "statistics contain NaN or inf")
    diff = mu1 - mu2
    covmean = linalg.sqrtm(c1 @ c2)
    if not np.isfinite(covmean).all():
        offset = np.eye(d) * _FID_EPS
        covmean = linalg.sqrtm((c1 + offset) @ (c2 + offset))
    if np.iscomplexobj(covmean):
        imag = float(np.max(np.abs(np.diagonal(covmean).imag)))
        if imag > _IMAG_ATOL:
            raise InputError("cov1/cov2", "matrix square root of the covariance product is complex",
                             expected=f"imaginary part <= {_IMAG_ATOL}", found=f"{imag:.3g}")
        covmean = covmean.real
    return float(diff @ diff + np.trace(c1) + np.trace(c2) - 2.0 * np.trace(covmean))


def fid_from_embeddings(a, b) -> float:
    """FID between two sets of embeddings ``(N, D)`` and ``(M, D)`` (real first, generated second)."""
    a, b = _matrix(a, "a", 2), _matrix(b, "b", 2)
    _same_width(a, b, ("a", "b"))
    return fid(*activation_stats(a), *activation_stats(b))


def diversity(emb, pairs: int = DIVERSITY_PAIRS, rng: np.random.Generator | None = None) -> float:
    """Mean distance between ``pairs`` random pairs (T2M ``calculate_diversity``).

    As in T2M the two index sets are drawn each without replacement, so ``N >= pairs`` is required;
    ``rng`` (default: ``np.random.default_rng(0)``) makes the draw reproducible.
    """
    arr = _matrix(emb, "emb")
    if not isinstance(pairs, (int, np.integer)) or pairs < 1 or arr.shape[0] < pairs:
        raise InputError("pairs", "diversity needs at least as many embeddings as pairs",
                         expected=f"1 <= pairs <= {arr.shape[0]} (the number of embeddings)", found=repr(pairs))
    rng = np.random.default_rng(0) if rng is None else rng
    first = rng.choice(arr.shape[0], pairs, replace=False)
    second = rng.choice(arr.shape[0], pairs, replace=False)
    return float(np.linalg.norm(arr[first] - arr[second], axis=1).mean())


def euclidean_distance_matrix(a, b) -> np.ndarray:
    """``(N, M)`` Euclidean distances between the rows of ``a`` and ``b`` (T2M's expansion
    ``|a|^2 - 2 a.b + |b|^2``; clipped at 0 before the root so rounding never gives NaN)."""
    a, b = _matrix(a, "a"), _matrix(b, "b")
    _same_width(a, b, ("a", "b"))
    sq = (a * a).sum(1)[:, None] - 2.0 * (a @ b.T) + (b * b).sum(1)[None, :]
    return np.sqrt(np.maximum(sq, 0.0))


def _matched(text_emb, motion_emb) -> tuple[np.ndarray, np.ndarray]:
    t, m = _matrix(text_emb, "text_emb"), _matrix(motion_emb, "motion_emb")
    _same_width(t, m, ("text_emb", "motion_emb"))
    if t.shape[0] != m.shape[0]:
        raise InputError("motion_emb", "text and motion embeddings must be matched pairs",
                         expected=f"{t.shape[0]} rows like text_emb", found=f"{m.shape[0]} rows")
    return t, m


def r_precision(text_emb, motion_emb, batch_size: int = R_PRECISION_BATCH, top_k: int = 3) -> np.ndarray:
    """R-Precision top-1..top_k, shape ``(top_k,)`` (T2M ``calculate_R_precision``).

    Row i of both arrays is a matched pair. Batches are formed in order, ``[0:32], [32:64], ...``; the
    remainder that does not fill a batch is dropped, as T2M's evaluation loader does
    (``drop_last=True``), so at least ``batch_size`` pairs are required. Within a batch each text
    ranks the batch's motions by distance (a stable sort, so ties go to the lower index) and counts
    as a hit at k when its own motion is among the first k.
    """
    t, m = _matched(text_emb, motion_emb)
    if not isinstance(batch_size, (int, np.integer)) or batch_size < 1 or t.shape[0] < batch_size:
        raise InputError("batch_size", "R-Precision needs at least one full batch of matched pairs",
                         expected=f"1 <= batch_size <= {t.shape[0]} (the number of pairs)", found=repr(batch_size))
    if not isinstance(top_k, (int, np.integer)) or not 1 <= top_k <= batch_size:
        raise InputError("top_k", "top_k out of range", expected=f"1..{batch_size}", found=repr(top_k))
    n_batches = t.shape[0] // batch_size
    hits = np.zeros(top_k, dtype=np.int64)
    for i in range(n_batches):
        s = slice(i * batch_size, (i + 1) * batch_size)
        order = np.argsort(euclidean_distance_matrix(t[s], m[s]), axis=1, kind="stable")
        # rank of the matched motion for each text; a hit at k when rank < k
        rank = np.argmax(order == np.arange(batch_size)[:, None], axis=1)
        hits += (rank[:, None] < np.arange(1, top_k + 1)[None, :]).sum(axis=0)
    return hits / float(n_batches * batch_size)


def matching_score(text_emb, motion_emb) -> float:
    """MM Dist: the mean Euclidean distance between matched text and motion embeddings (all pairs;
    T2M sums the trace of each batch's distance matrix, which is the same over its full batches)."""
    t, m = _matched(text_emb, motion_emb)
    return float(np.linalg.norm(t - m, axis=1).mean())


def topk_accuracy(logits_or_probs, labels, ks: Sequence[int] = (1, 3, 5)) -> dict[str, float]:
    """``{"top1": ..., "top3": ..., ...}``: the fraction of rows whose label is among the k highest scores.

    Scores may be logits or probabilities (only their order matters); ties are broken towards the
    lower class index (stable sort). A k larger than the number of classes counts every row.
    """
    scores = _matrix(logits_or_probs, "logits_or_probs")
    lab = np.asarray(labels)
    if lab.shape != (scores.shape[0],) or not np.issubdtype(lab.dtype, np.integer):
        raise InputError("labels", "one integer label per row of scores", expected=f"shape ({scores.shape[0]},) ints",
                         found=f"shape {lab.shape} {lab.dtype}")
    n_cls = scores.shape[1]
    if ((lab < 0) | (lab >= n_cls)).any():
        bad = int(lab[(lab < 0) | (lab >= n_cls)][0])
        raise InputError("labels", "label outside the score columns", expected=f"0..{n_cls - 1}", found=str(bad))
    if not ks or any(not isinstance(k, (int, np.integer)) or k < 1 for k in ks):
        raise InputError("ks", "top-k values must be positive ints", found=repr(tuple(ks)))
    order = np.argsort(-scores, axis=1, kind="stable")
    rank = np.argmax(order == lab[:, None], axis=1)
    return {f"top{int(k)}": float((rank < k).mean()) for k in ks}


def mean_confidence_interval(values) -> tuple[np.ndarray | float, np.ndarray | float]:
    """``(mean, 1.96 * std / sqrt(n))`` over the first axis (n repetitions), as T2M's
    ``get_metric_statistics`` (population std, ``ddof=0``). Scalars for 1-D input, arrays otherwise."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[0] < 1 or not np.isfinite(arr).all():
        raise InputError("values", "need one or more finite values, one per repetition",
                         found=f"shape {arr.shape}")
    mean, conf = arr.mean(axis=0), 1.96 * arr.std(axis=0) / np.sqrt(arr.shape[0])
    if arr.ndim == 1:
        return float(mean), float(conf)
    return mean, conf
