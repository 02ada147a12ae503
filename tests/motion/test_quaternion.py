"""Properties of the quaternion and 6-D rotation helpers, numpy and torch alike."""
from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hyperlora_core.motion import quaternion as Q
from hyperlora_core.motion import quaternion_torch as QT

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, (3,), elements=finite)
quat_raw = arrays(np.float64, (4,), elements=st.floats(-1, 1, allow_nan=False)).filter(lambda q: np.linalg.norm(q) > 0.1)
unit_quat = quat_raw.map(Q.qnormalize)
direction = vec3.filter(lambda v: np.linalg.norm(v) > 1e-2)


@given(unit_quat, vec3)
def test_rotation_preserves_length(q, v):
    assert np.isclose(np.linalg.norm(Q.qrot(q, v)), np.linalg.norm(v), atol=1e-9)


@given(unit_quat, unit_quat, vec3)
def test_product_composes_rotations(q, r, v):
    np.testing.assert_allclose(Q.qrot(Q.qmul(q, r), v), Q.qrot(q, Q.qrot(r, v)), atol=1e-9)


@given(unit_quat, vec3)
def test_inverse_undoes_rotation(q, v):
    np.testing.assert_allclose(Q.qrot(Q.qinv(q), Q.qrot(q, v)), v, atol=1e-9)


@given(direction, direction)
def test_between_maps_one_direction_onto_the_other(a, b):
    cos = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
    if cos < -1 + 1e-6:  # antiparallel: no unique shortest arc
        return
    rotated = Q.qrot(Q.qbetween(a, b), a)
    np.testing.assert_allclose(rotated / np.linalg.norm(rotated), b / np.linalg.norm(b), atol=1e-6)


@given(unit_quat, vec3)
def test_matrix_form_rotates_like_the_quaternion(q, v):
    np.testing.assert_allclose(Q.quat_to_matrix(q) @ v, Q.qrot(q, v), atol=1e-9)


@given(unit_quat)
def test_the_6d_form_is_the_matrix_first_two_columns(q):
    m = Q.quat_to_matrix(q)
    np.testing.assert_array_equal(Q.quat_to_cont6d(q), np.concatenate([m[:, 0], m[:, 1]]))


@given(st.floats(-np.pi, np.pi, allow_nan=False))
def test_y_rotation_keeps_y_and_turns_z_towards_x(angle):
    out = Q.qrot(Q.qyrot(angle), np.array([0.0, 1.0, 1.0]))
    np.testing.assert_allclose(out, [np.sin(angle), 1.0, np.cos(angle)], atol=1e-9)


@settings(max_examples=50)
@given(arrays(np.float64, (5, 4), elements=st.floats(-1, 1, allow_nan=False)).filter(
    lambda a: (np.linalg.norm(a, axis=-1) > 0.1).all()), arrays(np.float64, (5, 3), elements=finite))
def test_torch_twins_agree_with_numpy(qs, vs):
    qs = Q.qnormalize(qs)
    tq, tv = torch.from_numpy(qs), torch.from_numpy(vs)
    np.testing.assert_allclose(QT.qrot(tq, tv).numpy(), Q.qrot(qs, vs), atol=1e-9)
    np.testing.assert_allclose(QT.qmul(tq, tq.flip(0)).numpy(), Q.qmul(qs, qs[::-1]), atol=1e-9)
    np.testing.assert_allclose(QT.qinv(tq).numpy(), Q.qinv(qs), atol=0)
