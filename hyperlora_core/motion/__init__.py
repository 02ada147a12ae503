"""HumanML3D motion representation: skeleton, rotations, 263-d features <-> joints, joint metrics (numpy)."""
from .features import canonicalize, joints_to_features, retarget_to_target_skeleton
from .mirror import mirror_features, mirror_joints
from .recover import features_to_joints, features_to_joints_torch
from .skeleton import FEATURE_DIM, FPS, JOINT_NAMES, NUM_JOINTS, PARENTS

__all__ = [
    "FEATURE_DIM", "FPS", "JOINT_NAMES", "NUM_JOINTS", "PARENTS",
    "canonicalize", "joints_to_features", "retarget_to_target_skeleton",
    "features_to_joints", "features_to_joints_torch", "mirror_features", "mirror_joints",
]
from .metrics import (  # noqa: E402
    clip_metrics,
    foot_contact_ratio,
    foot_skating_ratio,
    ground_penetration,
    mean_jerk,
    mean_speed,
    root_path_length,
)

__all__ += [
    "clip_metrics", "foot_contact_ratio", "foot_skating_ratio", "ground_penetration",
    "mean_jerk", "mean_speed", "root_path_length",
]
