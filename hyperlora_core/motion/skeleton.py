"""SMPL-22 skeleton of HumanML3D (docs/design.md §3): joint order, parents, chains, offsets.

Numbers are the dataset's: the raw offset directions and kinematic chains of HumanML3D's
``paramUtil`` and the target bone lengths that every processed clip is retargeted to.
"""
from __future__ import annotations

import numpy as np

FPS = 20
NUM_JOINTS = 22
FEATURE_DIM = 263
MIN_FRAMES = 40
MAX_FRAMES = 196  # longest padded clip; raw clips are < 200 frames
FRAME_UNIT = 4  # the VAE halves time twice

JOINT_NAMES = (
    "pelvis", "L_hip", "R_hip", "spine1", "L_knee", "R_knee", "spine2", "L_ankle", "R_ankle",
    "spine3", "L_foot", "R_foot", "neck", "L_collar", "R_collar", "head", "L_shoulder",
    "R_shoulder", "L_elbow", "R_elbow", "L_wrist", "R_wrist",
)
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

PARENTS = np.array([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19])

KINEMATIC_CHAINS = (
    (0, 2, 5, 8, 11),
    (0, 1, 4, 7, 10),
    (0, 3, 6, 9, 12, 15),
    (9, 14, 17, 19, 21),
    (9, 13, 16, 18, 20),
)

# Unit direction of each bone in the rest pose (HumanML3D's t2m_raw_offsets).
RAW_OFFSETS = np.array(
    [
        [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0],
        [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0],
        [-1, 0, 0], [0, 0, 1], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0],
        [0, -1, 0],
    ],
    dtype=np.float64,
)

# Target bone length of the bone ending at each joint (index 0, the root, has none).
BONE_LENGTHS = np.array(
    [
        0.0, 0.103074, 0.109883, 0.131568, 0.393623, 0.390188, 0.143190, 0.432433, 0.425643,
        0.057365, 0.143382, 0.149419, 0.219360, 0.137487, 0.143383, 0.103039, 0.131614,
        0.122984, 0.256840, 0.263092, 0.266012, 0.269876,
    ],
    dtype=np.float64,
)

TARGET_OFFSETS = RAW_OFFSETS * BONE_LENGTHS[:, None]

# Joints used by the processing (HumanML3D motion_process.py).
FOOT_LEFT = (7, 10)  # L_ankle, L_foot
FOOT_RIGHT = (8, 11)  # R_ankle, R_foot
FEET = (10, 11)  # the joints the foot-skating metric looks at
FACE_JOINTS = (2, 1, 17, 16)  # R_hip, L_hip, R_shoulder, L_shoulder
LEG_SCALE_JOINTS = (5, 8)  # R_knee, R_ankle: leg length sets the retarget scale
CONTACT_VELOCITY_THRESHOLD = 0.002  # squared displacement per frame
FORWARD_SMOOTH_SIGMA = 20.0

# Left/right pairs for mirroring (HumanML3D's M files swap these and negate x).
LEFT_JOINTS = (1, 4, 7, 10, 13, 16, 18, 20)
RIGHT_JOINTS = (2, 5, 8, 11, 14, 17, 19, 21)
MIRROR_PERMUTATION = np.arange(NUM_JOINTS)
MIRROR_PERMUTATION[list(LEFT_JOINTS)] = RIGHT_JOINTS
MIRROR_PERMUTATION[list(RIGHT_JOINTS)] = LEFT_JOINTS

# Slices of the 263-d feature vector (docs/design.md §3).
ROOT_ROT_VEL = slice(0, 1)
ROOT_LIN_VEL = slice(1, 3)
ROOT_HEIGHT = slice(3, 4)
RIC = slice(4, 67)
ROT6D = slice(67, 193)
LOCAL_VEL = slice(193, 259)
CONTACTS = slice(259, 263)
FEATURE_SLICES = {
    "root_rot_vel": ROOT_ROT_VEL,
    "root_lin_vel": ROOT_LIN_VEL,
    "root_height": ROOT_HEIGHT,
    "ric": RIC,
    "rot6d": ROT6D,
    "local_vel": LOCAL_VEL,
    "contacts": CONTACTS,
}


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """Length of every bone (child 1..21) of a (..., 22, 3) pose; index 0 is 0."""
    joints = np.asarray(joints)
    vec = joints[..., 1:, :] - joints[..., PARENTS[1:], :]
    out = np.zeros(joints.shape[:-1])
    out[..., 1:] = np.linalg.norm(vec, axis=-1)
    return out
