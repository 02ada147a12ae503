"""Arrow schema of the output shards: one row per generated (``augment``) or restyled (``transfer``) clip, v3.

Arrays are stored as flat float32 lists (row-major) with their frame count in ``length``, so that
plain ``pyarrow.parquet.read_table`` or ``pandas.read_parquet`` can load a shard and get a clip back
with ``np.asarray(row["joints"]).reshape(row["length"], 22, 3)``. The schema version is written into
the Parquet metadata under ``hyperlora.schema_version`` (``b"3"``).

Columns, in order (``null`` marks the nullable ones):

=========================  ================  ==========================================================
column                     type              meaning
=========================  ================  ==========================================================
clip_id                    int64             stable id of the (prompt, style, variant) or transfer item
name                       string            file-safe clip name (``[A-Za-z0-9._-]``), e.g. for exports
job                        string            ``"augment"`` (text x style) or ``"transfer"`` (restyle)
prompt_id                  string            id of the prompt (HumanML3D caption id, or the clip name)
prompt                     string            the prompt text; ``""`` when sampling had no text
style_id                   string, null      id of the style reference clip; null for unstylized rows
style_label                string, null      the reference's style name (e.g. ``"Chicken"``); null idem
source_id                  string, null      transfer only: id of the restyled source clip
variant                    int32             index of the sample among those of the same (prompt, style)
seed                       int64             noise seed of the sample; ``-1`` for transfer (no noise)
length                     int32             number of frames T (20 fps by default, see ``fps``)
fps                        float32           frame rate of ``joints`` and ``features``
style_embedding            list<f32>, null   f_theta embedding of the style reference; null if unstylized
generated_style_embedding  list<f32>         f_theta embedding of the generated clip (empty: not computed)
joints                     list<f32>         T*22*3 joint positions in metres, y up (flat row-major)
features                   list<f32>, null   T*263 HumanML3D features; null when not requested
sampler                    string            JSON object of the sampler settings used for the row
model_hash                 string            content hash of the model weights that produced the row
foot_skating_ratio         float32           GMD/SMooDi foot skating ratio (docs/design.md section 6)
style_similarity           float32, null     cosine of the two embeddings; null when there is no style
ground_penetration         float32           mean depth below the floor (m)
mean_jerk                  float32           mean third derivative magnitude (m/s^3); NaN under 4 frames
foot_contact_ratio         float32           fraction of frames with a foot on the floor
root_path_length           float32           distance the root travels on the floor plane (m)
mean_speed                 float32           mean planar root speed (m/s)
style_pred_label           string, null      the style classifier's top-1 style for the generated clip
style_pred_prob            float32, null     that style's probability
style_ref_prob             float32, null     the probability of the reference's style_label; null when the
                                             row has no label or the classifier does not know it
text_match_distance        float32, null     Euclidean distance of the clip's and the prompt's embeddings
                                             in the text-motion evaluator (MM Dist of one pair); null
                                             without a prompt
scorer_hash                string, null      content hash of the classifier + evaluator; null when the
                                             job ran without scorers (then the four columns above are null)
=========================  ================  ==========================================================

Version 2 (read, never written) is version 3 without the five scorer columns (readers give nulls).

Version 1 (read, never written) had ``prompt``, ``style``, ``style_ref``, ``variant``, ``seed``,
``length``, ``features`` (required), ``joints`` (nullable) and the six joint metrics.
"""
from __future__ import annotations

import pyarrow as pa

CLIP_SHARD_VERSION = 3
SCHEMA_VERSION_KEY = b"hyperlora.schema_version"

_F32_LIST = pa.list_(pa.float32())

# The metric columns, in schema order; the values of hyperlora_core.motion.clip_metrics plus the
# style similarity the pipeline computes from the two embeddings.
METRIC_COLUMNS = ("foot_skating_ratio", "style_similarity", "ground_penetration", "mean_jerk",
                  "foot_contact_ratio", "root_path_length", "mean_speed")

# Per-clip scores of the evaluation's judges (docs/design.md section 6): the style classifier behind SRA and
# the text-motion evaluator behind R-Precision / MM Dist. Float ones in schema order:
SCORE_COLUMNS = ("style_pred_prob", "style_ref_prob", "text_match_distance")
SCORER_COLUMNS = ("style_pred_label", *SCORE_COLUMNS, "scorer_hash")

CLIP_SHARD_SCHEMA = pa.schema(
    [
        pa.field("clip_id", pa.int64(), nullable=False),
        pa.field("name", pa.string(), nullable=False),
        pa.field("job", pa.string(), nullable=False),
        pa.field("prompt_id", pa.string(), nullable=False),
        pa.field("prompt", pa.string(), nullable=False),
        pa.field("style_id", pa.string()),
        pa.field("style_label", pa.string()),
        pa.field("source_id", pa.string()),
        pa.field("variant", pa.int32(), nullable=False),
        pa.field("seed", pa.int64(), nullable=False),
        pa.field("length", pa.int32(), nullable=False),
        pa.field("fps", pa.float32(), nullable=False),
        pa.field("style_embedding", _F32_LIST),
        pa.field("generated_style_embedding", _F32_LIST, nullable=False),
        pa.field("joints", _F32_LIST, nullable=False),
        pa.field("features", _F32_LIST),
        pa.field("sampler", pa.string(), nullable=False),
        pa.field("model_hash", pa.string(), nullable=False),
    ]
    + [pa.field(name, pa.float32(), nullable=name == "style_similarity") for name in METRIC_COLUMNS]
    + [pa.field("style_pred_label", pa.string())]
    + [pa.field(name, pa.float32()) for name in SCORE_COLUMNS]
    + [pa.field("scorer_hash", pa.string())],
    metadata={SCHEMA_VERSION_KEY: str(CLIP_SHARD_VERSION).encode()},
)

# What version 2 shards hold: the same columns without the scorer ones.
CLIP_SHARD_SCHEMA_V2 = pa.schema([f for f in CLIP_SHARD_SCHEMA if f.name not in SCORER_COLUMNS],
                                 metadata={SCHEMA_VERSION_KEY: b"2"})


def schema_for_version(version: int | None) -> pa.Schema:
    """The columns a shard of ``version`` must have (unknown or missing: the current schema)."""
    return CLIP_SHARD_SCHEMA_V2 if version == 2 else CLIP_SHARD_SCHEMA


JOBS = ("augment", "transfer")

# What a reader of someone else's shards (any version) needs at the least to get a clip back:
# these columns, plus at least one of MOTION_COLUMNS (v1 always has features, v2 always joints).
REQUIRED_CLIP_COLUMNS = ("clip_id", "name", "length")
MOTION_COLUMNS = ("joints", "features")
