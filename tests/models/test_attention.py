"""Rotary position embedding of the temporal attention: the tables and the pairwise rotation as written."""
from __future__ import annotations

import math

import torch

from hyperlora_core.models.attention import ROPE_BASE, _rotate, rotary_tables


def test_the_tables_are_the_float64_angles_position_times_base_to_the_minus_2i_over_d_then_cast():
    cos, sin = rotary_tables(5, 6)
    assert cos.shape == sin.shape == (5, 3) and cos.dtype == torch.float32
    for p in range(5):
        for i in range(3):
            angle = p * ROPE_BASE ** (-2 * i / 6)
            assert cos[p, i].item() == torch.tensor(math.cos(angle), dtype=torch.float64).float().item()
            assert sin[p, i].item() == torch.tensor(math.sin(angle), dtype=torch.float64).float().item()
    c64, _ = rotary_tables(700, 48, dtype=torch.float64)
    freq = ROPE_BASE ** (-torch.arange(0, 48, 2, dtype=torch.float64) / 48)
    torch.testing.assert_close(c64, (torch.arange(700, dtype=torch.float64)[:, None] * freq).cos(), rtol=0, atol=0)
    meta_cos, meta_sin = rotary_tables(4, 6, device=torch.device("meta"))
    assert meta_cos.device.type == meta_sin.device.type == "meta"


def test_each_even_odd_channel_pair_turns_by_its_own_angle_in_place():
    x = torch.arange(1.0, 9.0).reshape(1, 1, 1, 8)  # pairs (1, 2), (3, 4), (5, 6), (7, 8)
    angles = torch.tensor([[0.0, math.pi / 2, math.pi, 0.3]])
    out = _rotate(x, angles.cos(), angles.sin())
    c, s = math.cos(0.3), math.sin(0.3)
    want = torch.tensor([1.0, 2.0, -4.0, 3.0, -5.0, -6.0, 7 * c - 8 * s, 7 * s + 8 * c])
    torch.testing.assert_close(out.reshape(-1), want, rtol=0, atol=1e-6)
