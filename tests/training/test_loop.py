"""The training loop's learning-rate schedule: constant, or held then cosine-decayed, by step alone."""
from __future__ import annotations

import math

import pytest
import torch

from hyperlora_core.training.loop import LoopConfig, train_loop


def test_the_default_schedule_is_constant():
    cfg = LoopConfig(steps=100, lr=1e-3)
    assert {cfg.lr_at(s) for s in range(0, 101, 10)} == {1e-3}


def test_stable_then_cosine_holds_then_decays_to_the_floor():
    cfg = LoopConfig(steps=100, lr=1e-3, decay_start=0.5, min_lr_ratio=0.1)
    assert cfg.lr_at(0) == cfg.lr_at(49) == 1e-3
    assert cfg.lr_at(75) == pytest.approx(1e-4 + 0.5 * 9e-4 * (1 + math.cos(math.pi * 0.5)))
    assert cfg.lr_at(100) == pytest.approx(1e-4)
    lrs = [cfg.lr_at(s) for s in range(50, 101)]
    assert all(a >= b for a, b in zip(lrs, lrs[1:]))


def test_a_resumed_run_follows_the_same_schedule_as_an_uninterrupted_one(tmp_path):
    def run(run_dir, stop_at=None):
        torch.manual_seed(0)
        w = torch.nn.Linear(2, 1)
        seen = []
        cfg = LoopConfig(steps=8, lr=0.1, log_every=4, save_every=4, decay_start=0.25)

        def step(rng, k):
            x = torch.from_numpy(rng.standard_normal((4, 2)).astype("float32"))
            return {"loss": (w(x) ** 2).mean()}

        opt_lrs = []
        original = torch.optim.Adam.step

        def spy(self, *a, **kw):
            opt_lrs.append(self.param_groups[0]["lr"])
            return original(self, *a, **kw)

        torch.optim.Adam.step = spy
        try:
            if stop_at:
                train_loop("t", run_dir, {"w": w}, list(w.parameters()), step,
                           LoopConfig(**{**cfg.__dict__, "steps": stop_at}), log=seen.append)
            train_loop("t", run_dir, {"w": w}, list(w.parameters()), step, cfg, log=seen.append)
        finally:
            torch.optim.Adam.step = original
        return opt_lrs, w.weight.detach().clone()

    whole, _ = run(tmp_path / "a")
    assert whole == pytest.approx([LoopConfig(steps=8, lr=0.1, decay_start=0.25).lr_at(s) for s in range(8)])
    # interrupted at step 4 (a checkpoint), then resumed with the full schedule
    resumed, _ = run(tmp_path / "b", stop_at=4)
    assert resumed[4:] == pytest.approx(whole[4:])


def test_warm_restarts_repeat_the_single_cycle_schedule_exactly():
    one = LoopConfig(steps=100, lr=1e-3, decay_start=0.5, min_lr_ratio=0.1)
    two = LoopConfig(steps=200, lr=1e-3, decay_start=0.5, min_lr_ratio=0.1, cycles=2)
    # An extended run resumes from the shorter run's checkpoint: its first cycle must be that run's schedule.
    assert [two.lr_at(s) for s in range(100)] == [one.lr_at(s) for s in range(100)]
    assert [two.lr_at(s) for s in range(100, 200)] == [one.lr_at(s) for s in range(100)]
    assert two.lr_at(100) == 1e-3 and two.lr_at(99) < 2e-4  # the restart jumps back to the full rate
    assert two.lr_at(200) == pytest.approx(1e-4)


@pytest.mark.parametrize("cycles", [0, 3, 1.5])
def test_cycles_must_divide_the_steps(cycles):
    with pytest.raises(ValueError, match="LoopConfig.cycles"):
        LoopConfig(steps=100, cycles=cycles)
