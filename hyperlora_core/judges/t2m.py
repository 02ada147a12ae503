"""The published T2M text–motion matching evaluator (Guo et al. 2022, "Generating Diverse and Natural 3D
Human Motions from Text", CVPR; the HumanML3D benchmark's judge), so that R-Precision, MM Dist, FID and
Diversity on real data are comparable with the paper's table (docs/design.md §6).

Layout and numbers are those of the public reference code (``EricGuo5513/text-to-motion``), read for
facts only:

* ``networks/modules.py``: :class:`MovementConvEncoder` (``main`` = Conv1d(259->512, k4 s2 p1), Dropout 0.2,
  LeakyReLU 0.2, Conv1d(512->512, k4 s2 p1), Dropout, LeakyReLU; ``out_net`` Linear 512->512),
  :class:`TextEncoderBiGRUCo` (``pos_emb`` Linear 15->300 added to the 300-d word vector, ``input_emb``
  300->512, bidirectional ``gru`` 512, a learned initial state ``hidden [2, 1, 512]``, ``output_net`` =
  Linear 1024->512, LayerNorm, LeakyReLU, Linear 512->512 on the two final states) and
  :class:`MotionEncoderBiGRUCo` (the same over movements: 512->1024, GRU 1024, ``hidden [2, 1, 1024]``,
  ``output_net`` 2048->1024->512).
* ``networks/evaluator_wrapper.py``: sizes (dim_pose 263, word 300, POS one-hot 15, max text length 20,
  text hidden 512, motion hidden 1024, co-embedding 512), the checkpoint
  ``checkpoints/t2m/text_mot_match/model/finest.tar`` with entries ``text_encoder``,
  ``movement_encoder``, ``motion_encoder`` (``networks/trainers.py`` also saves optimizer states,
  ``epoch`` and ``iter``, ignored here), and the motion path: features without the last 4 (foot
  contact) dims -> movement encoder -> motion encoder with ``lengths // unit_length`` (4).
* ``data/dataset.py`` (``Text2MotionDatasetV2``): captions as their ``word/POS`` tokens, cropped to 20,
  wrapped in ``sos/OTHER`` .. ``eos/OTHER`` (so at most 22), padded with ``unk/OTHER`` to 22; motions
  normalised with the evaluator's own statistics (``checkpoints/t2m/Comp_v6_KLD01/meta/mean.npy`` and
  ``std.npy``, not the dataset's), cut to a multiple of 4, zero-padded to 196 frames.
* ``utils/word_vectorizer.py`` (as in the author's ``EricGuo5513/momask-codes``): GloVe vectors
  ``our_vab_data.npy`` indexed by ``our_vab_idx.pkl`` for the words of ``our_vab_words.pkl``; the POS
  one-hot over 15 categories, where a few motion words override the tagger's POS (``VIP_WORDS``);
  unknown words read as ``unk`` with POS ``OTHER``.

Deliberate differences: the reference crops each clip at a random offset and one time in three drops one
more unit; here a clip is read from frame 0 and cut to ``min(T, 196) // 4 * 4`` frames, so an embedding
is a function of the clip. Sequences are packed with ``enforce_sorted=False`` (the reference sorts the
batch by length instead): same numbers, input order kept. Padding is always to 196 frames, because the
reference's unmasked convs read the zero padding just past a clip: padding to anything shorter would
change the embeddings of the longest clips.

Nothing here unpickles freely: the checkpoint is read with ``torch.load(weights_only=True)``, the GloVe
array with ``numpy.load(allow_pickle=False)``, and the two vocabulary pickles with
:class:`PlainUnpickler`, which refuses every global, so only plain containers, strings and numbers load.
A vocabulary pickled with numpy integers (or any class) is refused rather than executed.
"""
from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch
import torch.nn as nn
from torch.nn.utils.rnn import pack_padded_sequence

from hyperlora_core.errors import InputError

__all__ = [
    "DIM_POSE", "DIM_WORD", "DIM_POS_OHOT", "MAX_TEXT_LEN", "UNIT_LENGTH", "MAX_MOTION_LENGTH", "CHECKPOINT_PARTS",
    "POS_ENUMERATOR", "VIP_WORDS", "MovementConvEncoder", "TextEncoderBiGRUCo", "MotionEncoderBiGRUCo",
    "T2MEvaluator", "t2m_evaluator_from_state", "load_t2m_evaluator", "PlainUnpickler", "load_plain_pickle",
    "WordVectorizer", "T2MScorer", "load_t2m_scorer",
]

DIM_POSE = 263
DIM_WORD = 300
MAX_TEXT_LEN = 20  # tokens kept; sos/eos make the padded text 22 long
UNIT_LENGTH = 4
MAX_MOTION_LENGTH = 196
CONTACT_DIMS = 4  # the last four features (foot contacts) are not fed to the movement encoder
CHECKPOINT_PARTS = ("text_encoder", "movement_encoder", "motion_encoder")

POS_ENUMERATOR = {
    "VERB": 0, "NOUN": 1, "DET": 2, "ADP": 3, "NUM": 4, "AUX": 5, "PRON": 6, "ADJ": 7, "ADV": 8,
    "Loc_VIP": 9, "Body_VIP": 10, "Obj_VIP": 11, "Act_VIP": 12, "Desc_VIP": 13, "OTHER": 14,
}
DIM_POS_OHOT = len(POS_ENUMERATOR)
# Words whose POS is replaced by a motion category, checked in this order (the reference's VIP_dict order).
VIP_WORDS: dict[str, tuple[str, ...]] = {
    "Loc_VIP": ("left", "right", "clockwise", "counterclockwise", "anticlockwise", "forward", "back",
                "backward", "up", "down", "straight", "curve"),
    "Body_VIP": ("arm", "chin", "foot", "feet", "face", "hand", "mouth", "leg", "waist", "eye", "knee",
                 "shoulder", "thigh"),
    "Obj_VIP": ("stair", "dumbbell", "chair", "window", "floor", "car", "ball", "handrail", "baseball",
                "basketball"),
    "Act_VIP": ("walk", "run", "swing", "pick", "bring", "kick", "put", "squat", "throw", "hop", "dance", "jump",
                "turn", "stumble", "stop", "sit", "lift", "lower", "raise", "wash", "stand", "kneel", "stroll",
                "rub", "bend", "balance", "flap", "jog", "shuffle", "lean", "rotate", "spin", "spread", "climb"),
    "Desc_VIP": ("slowly", "carefully", "fast", "careful", "slow", "quickly", "happy", "angry", "sad", "happily",
                 "angrily", "sadly"),
}


# --------------------------------------------------------------------------------------------------
# architecture (key names and shapes are the published checkpoint's)


class MovementConvEncoder(nn.Module):
    """Per-unit movement features: ``[B, T, 259] -> [B, T/4, 512]`` (two stride-2 convs, then a linear)."""

    def __init__(self, input_size: int = DIM_POSE - CONTACT_DIMS, hidden_size: int = 512, output_size: int = 512):
        super().__init__()
        # indices 0..5 are the checkpoint's main.<i> keys: conv, dropout, act, conv, dropout, act
        self.main = nn.Sequential(nn.Conv1d(input_size, hidden_size, 4, 2, 1), nn.Dropout(0.2), nn.LeakyReLU(0.2),
                                  nn.Conv1d(hidden_size, output_size, 4, 2, 1), nn.Dropout(0.2), nn.LeakyReLU(0.2))
        self.out_net = nn.Linear(output_size, output_size)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.out_net(self.main(inputs.permute(0, 2, 1)).permute(0, 2, 1))


class _BiGRUCo(nn.Module):
    """A bidirectional GRU from a learned initial state; the two final states -> ``output_net``."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int):
        super().__init__()
        self.input_emb = nn.Linear(input_size, hidden_size)
        self.gru = nn.GRU(hidden_size, hidden_size, batch_first=True, bidirectional=True)
        self.output_net = nn.Sequential(nn.Linear(2 * hidden_size, hidden_size), nn.LayerNorm(hidden_size),
                                        nn.LeakyReLU(0.2), nn.Linear(hidden_size, output_size))
        self.hidden = nn.Parameter(torch.randn(2, 1, hidden_size))

    def _encode(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        h0 = self.hidden.repeat(1, x.shape[0], 1)
        packed = pack_padded_sequence(self.input_emb(x), torch.as_tensor(lengths, dtype=torch.long).cpu(),
                                      batch_first=True, enforce_sorted=False)
        _, last = self.gru(packed, h0)
        return self.output_net(torch.cat([last[0], last[1]], dim=-1))


class TextEncoderBiGRUCo(_BiGRUCo):
    """Word vectors ``[B, L, 300]`` + POS one-hots ``[B, L, 15]`` + lengths -> ``[B, 512]``."""

    def __init__(self, word_size: int = DIM_WORD, pos_size: int = DIM_POS_OHOT, hidden_size: int = 512,
                 output_size: int = 512):
        super().__init__(word_size, hidden_size, output_size)
        self.pos_emb = nn.Linear(pos_size, word_size)

    def forward(self, word_embs: torch.Tensor, pos_onehot: torch.Tensor, cap_lens: torch.Tensor) -> torch.Tensor:
        return self._encode(word_embs + self.pos_emb(pos_onehot), cap_lens)


class MotionEncoderBiGRUCo(_BiGRUCo):
    """Movements ``[B, T/4, 512]`` + unit lengths -> ``[B, 512]``."""

    def __init__(self, input_size: int = 512, hidden_size: int = 1024, output_size: int = 512):
        super().__init__(input_size, hidden_size, output_size)

    def forward(self, movements: torch.Tensor, m_lens: torch.Tensor) -> torch.Tensor:
        return self._encode(movements, m_lens)


class T2MEvaluator(nn.Module):
    """The three published encoders; embeddings are the raw (unnormalised) 512-d co-embeddings."""

    def __init__(self):
        super().__init__()
        self.text_encoder = TextEncoderBiGRUCo()
        self.movement_encoder = MovementConvEncoder()
        self.motion_encoder = MotionEncoderBiGRUCo()

    def embed_motion(self, motions: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """Evaluator-normalised ``[B, 196, 263]`` (zero-padded) and frame lengths (multiples of 4) -> ``[B, 512]``."""
        movements = self.movement_encoder(motions[..., :-CONTACT_DIMS])
        return self.motion_encoder(movements, torch.as_tensor(lengths, dtype=torch.long) // UNIT_LENGTH)

    def embed_text(self, word_embs: torch.Tensor, pos_onehot: torch.Tensor, cap_lens: torch.Tensor) -> torch.Tensor:
        return self.text_encoder(word_embs, pos_onehot, cap_lens)


def t2m_evaluator_from_state(obj: Any, source: str) -> T2MEvaluator:
    """Build :class:`T2MEvaluator` from a loaded ``finest.tar`` dict; every part is loaded strictly and a
    missing, unexpected or misshapen key raises :class:`InputError` naming the part and the key."""
    from hyperlora_core.models.checkpoint import load_state_dict_strict

    if not isinstance(obj, Mapping):
        raise InputError(source, "not a T2M evaluator checkpoint", expected=f"a dict with {list(CHECKPOINT_PARTS)}",
                         found=type(obj).__name__)
    model = T2MEvaluator()
    for part in CHECKPOINT_PARTS:
        sd = obj.get(part)
        if not isinstance(sd, Mapping):
            raise InputError(source, "not a T2M evaluator checkpoint (text_mot_match/model/finest.tar)", field=part,
                             expected="a state dict", found="no such entry" if sd is None else type(sd).__name__)
        bad = [k for k, v in sd.items() if not isinstance(v, torch.Tensor)]
        if bad:
            raise InputError(source, "state dict holds a non-tensor entry", field=f"{part}.{bad[0]}",
                             expected="a tensor", found=type(sd[bad[0]]).__name__)
        load_state_dict_strict(getattr(model, part), dict(sd), source, what=f"T2M {part}")
    return model.eval()


def load_t2m_evaluator(finest_tar_path: str | os.PathLike) -> T2MEvaluator:
    """Read ``text_mot_match/model/finest.tar`` with ``torch.load(weights_only=True)``; see
    :func:`t2m_evaluator_from_state`."""
    from hyperlora_core.models.checkpoint import read_torch_checkpoint

    return t2m_evaluator_from_state(read_torch_checkpoint(finest_tar_path), str(finest_tar_path))


# --------------------------------------------------------------------------------------------------
# GloVe vocabulary


class PlainUnpickler(pickle.Unpickler):
    """An unpickler that resolves no global at all: dicts, lists, tuples, sets, str, bytes, int, float,
    bool and None load; anything naming a class or function (``os.system``, ``numpy`` scalars, ...) is
    refused before it could be imported or called."""

    def find_class(self, module: str, name: str):
        raise pickle.UnpicklingError(f"refused global {module}.{name} (only plain data may be unpickled)")


def load_plain_pickle(path: str | os.PathLike) -> Any:
    """Load ``path`` with :class:`PlainUnpickler`; any refusal or damage is an :class:`InputError`."""
    p = Path(path)
    if not p.is_file():
        raise InputError(str(p), "vocabulary file not found", expected="an existing pickle file", found="no such file")
    try:
        with open(p, "rb") as f:
            return PlainUnpickler(f).load()
    except Exception as e:  # UnpicklingError, EOFError, ValueError from a damaged stream, ...
        raise InputError(str(p), "unreadable or unsafe pickle", expected="a pickle of plain lists/dicts/str/int",
                         found=f"{type(e).__name__}: {e}") from None


class WordVectorizer:
    """GloVe vectors and POS one-hots for ``word/POS`` tokens (``utils/word_vectorizer.py``, ``our_vab``)."""

    def __init__(self, glove_dir: str | os.PathLike, prefix: str = "our_vab"):
        d = Path(glove_dir)
        data_path = d / f"{prefix}_data.npy"
        if not data_path.is_file():
            raise InputError(str(data_path), "GloVe vectors not found", expected="a .npy file", found="no such file")
        try:
            vectors = np.load(data_path, allow_pickle=False)
        except Exception as e:
            raise InputError(str(data_path), "unreadable GloVe vectors", expected="a numeric .npy array",
                             found=f"{type(e).__name__}: {e}") from None
        if vectors.ndim != 2 or vectors.shape[1] != DIM_WORD or not np.issubdtype(vectors.dtype, np.number):
            raise InputError(str(data_path), "GloVe vectors have the wrong shape", expected=f"(N, {DIM_WORD}) numbers",
                             found=f"{vectors.shape} {vectors.dtype}")
        words_path, idx_path = d / f"{prefix}_words.pkl", d / f"{prefix}_idx.pkl"
        words = load_plain_pickle(words_path)
        word2idx = load_plain_pickle(idx_path)
        if not isinstance(words, (list, tuple)) or not all(isinstance(w, str) for w in words):
            raise InputError(str(words_path), "not a word list", expected="a list of str", found=type(words).__name__)
        if not isinstance(word2idx, dict):
            raise InputError(str(idx_path), "not a word index", expected="a dict str -> int",
                             found=type(word2idx).__name__)
        for w in words:
            i = word2idx.get(w)
            if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < len(vectors):
                raise InputError(str(idx_path), "word index does not cover the word list", field=repr(w),
                                 expected=f"an int in [0, {len(vectors)})", found=repr(i))
        if "unk" not in words:
            raise InputError(str(words_path), "vocabulary has no 'unk' entry", field="unk",
                             expected="'unk' (read for every unknown word)", found="absent")
        self.word2vec = {w: vectors[word2idx[w]].astype(np.float32) for w in words}

    def __len__(self) -> int:
        return len(self.word2vec)

    @staticmethod
    def pos_onehot(pos: str) -> np.ndarray:
        v = np.zeros(DIM_POS_OHOT, dtype=np.float32)
        v[POS_ENUMERATOR.get(pos, POS_ENUMERATOR["OTHER"])] = 1.0
        return v

    def __getitem__(self, token: str) -> tuple[np.ndarray, np.ndarray]:
        """``"word/POS"`` -> (300-d vector, 15-d one-hot); a motion word's VIP category overrides its POS."""
        word, sep, pos = token.rpartition("/")
        if not sep or not word:
            raise InputError(repr(token), "malformed caption token", expected="word/POS", found=repr(token))
        if word not in self.word2vec:
            return self.word2vec["unk"], self.pos_onehot("OTHER")
        vip = next((key for key, values in VIP_WORDS.items() if word in values), None)
        return self.word2vec[word], self.pos_onehot(vip or pos)

    def encode(self, tokens: Sequence[str]) -> tuple[np.ndarray, np.ndarray, int]:
        """One caption's tokens -> (word vectors ``[22, 300]``, POS ``[22, 15]``, real length incl. sos/eos)."""
        tokens = ["sos/OTHER", *list(tokens)[:MAX_TEXT_LEN], "eos/OTHER"]
        sent_len = len(tokens)
        tokens += ["unk/OTHER"] * (MAX_TEXT_LEN + 2 - sent_len)
        pairs = [self[t] for t in tokens]
        return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs]), sent_len


# --------------------------------------------------------------------------------------------------
# scorer


class T2MScorer:
    """The published evaluator with its statistics and vocabulary: raw clips and caption tokens in,
    512-d numpy embeddings out (Euclidean space, as the paper's metrics use)."""

    def __init__(self, evaluator: T2MEvaluator, mean: np.ndarray, std: np.ndarray, vectorizer: WordVectorizer,
                 batch_size: int = 32):
        mean = np.asarray(mean, dtype=np.float32).reshape(-1)
        std = np.asarray(std, dtype=np.float32).reshape(-1)
        if mean.shape != (DIM_POSE,) or std.shape != (DIM_POSE,) or not (std > 0).all():
            raise InputError("T2MScorer", "bad evaluator statistics", field="mean/std",
                             expected=f"({DIM_POSE},) arrays, std > 0", found=f"{mean.shape} and {std.shape}")
        self.evaluator = evaluator.eval()
        self.mean, self.std = mean, std
        self.vectorizer = vectorizer
        self.batch_size = batch_size

    def motion_embeddings(self, motions: Sequence[np.ndarray]) -> np.ndarray:
        """Denormalised ``(T, 263)`` clips -> ``[N, 512]`` float32, in input order."""
        out = []
        for s in range(0, len(motions), self.batch_size):
            chunk = motions[s:s + self.batch_size]
            x = np.zeros((len(chunk), MAX_MOTION_LENGTH, DIM_POSE), dtype=np.float32)
            lengths = []
            for i, m in enumerate(chunk):
                a = np.asarray(m, dtype=np.float32)
                if a.ndim != 2 or a.shape[1] != DIM_POSE or not np.isfinite(a).all():
                    raise InputError("motions", "not a finite (T, 263) clip", field=f"[{s + i}]",
                                     expected=f"(T, {DIM_POSE}) finite", found=str(a.shape))
                n = min(len(a), MAX_MOTION_LENGTH) // UNIT_LENGTH * UNIT_LENGTH
                if n < UNIT_LENGTH:
                    raise InputError("motions", "motion too short for the T2M evaluator", field=f"[{s + i}]",
                                     expected=f">= {UNIT_LENGTH} frames", found=f"{len(a)} frames")
                x[i, :n] = (a[:n] - self.mean) / self.std  # zero padding in normalised space, as the reference
                lengths.append(n)
            with torch.no_grad():
                out.append(self.evaluator.embed_motion(torch.from_numpy(x), torch.tensor(lengths)))
        return torch.cat(out).numpy().astype(np.float32) if out else np.zeros((0, 512), np.float32)

    def text_embeddings(self, token_lists: Sequence[Sequence[str]]) -> np.ndarray:
        """Captions as ``word/POS`` token lists (HumanML3D ``texts/*.txt`` second field, e.g.
        ``Caption.tokens``) -> ``[N, 512]`` float32. Plain prompts need a POS tagger first (spaCy in the
        reference), which this project does not ship."""
        out = []
        for s in range(0, len(token_lists), self.batch_size):
            enc = [self.vectorizer.encode(t) for t in token_lists[s:s + self.batch_size]]
            words = torch.from_numpy(np.stack([e[0] for e in enc]))
            pos = torch.from_numpy(np.stack([e[1] for e in enc]))
            with torch.no_grad():
                out.append(self.evaluator.embed_text(words, pos, torch.tensor([e[2] for e in enc])))
        return torch.cat(out).numpy().astype(np.float32) if out else np.zeros((0, 512), np.float32)


def load_t2m_scorer(finest_tar_path: str | os.PathLike, meta_dir: str | os.PathLike,
                    glove_dir: str | os.PathLike, prefix: str = "our_vab") -> T2MScorer:
    """The reference layout: ``checkpoints/t2m/text_mot_match/model/finest.tar``,
    ``checkpoints/t2m/Comp_v6_KLD01/meta`` (``mean.npy``, ``std.npy``) and ``glove/`` (``our_vab_*``)."""
    stats = []
    for name in ("mean.npy", "std.npy"):
        p = Path(meta_dir) / name
        if not p.is_file():
            raise InputError(str(p), "evaluator statistics not found", expected=f"a ({DIM_POSE},) .npy file",
                             found="no such file")
        try:
            stats.append(np.load(p, allow_pickle=False))
        except Exception as e:
            raise InputError(str(p), "unreadable evaluator statistics", expected=f"a ({DIM_POSE},) .npy file",
                             found=f"{type(e).__name__}: {e}") from None
    return T2MScorer(load_t2m_evaluator(finest_tar_path), stats[0], stats[1], WordVectorizer(glove_dir, prefix))
