"""Dataset readers: HumanML3D, 100STYLE (SMooDi layout) and clip libraries, with shared validation.

Every reader validates what it loads (shape, finiteness, length; float32 out), never unpickles user
files, and follows one convention for bad input: ``strict=True`` raises the first
:class:`~hyperlora_core.errors.InputError`; the default records problems in a :class:`ReadReport`
and goes on with the good files. The procedural corpus (``hyperlora_core.data.corpus``) reads its
datasets back through these readers, so the names exported here are the stable API.
"""
from ..arrays import check_features, check_joints, classify_clip_array, load_npy, safe_name
from .clips import ClipLibrary, ClipRecord, read_clip_library, write_clip_shard
from .humanml3d import Caption, HumanML3D, MotionEntry, base_id, is_mirrored
from .report import ReadReport, Skipped
from .style100 import StyleClip, StyleInfo, Style100, crop, random_crop, windows

__all__ = [
    "HumanML3D", "MotionEntry", "Caption", "is_mirrored", "base_id",
    "Style100", "StyleClip", "StyleInfo", "crop", "random_crop", "windows",
    "read_clip_library", "write_clip_shard", "ClipLibrary", "ClipRecord", "safe_name",
    "ReadReport", "Skipped",
    "load_npy", "check_features", "check_joints", "classify_clip_array",
]
