"""A training run resumes exactly where its last checkpoint left it."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hyperlora_core.errors import InputError
from hyperlora_core.training.state import TrainState, load_state, save_state


def _run(steps, run_dir, resume):
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    rng = np.random.default_rng(0)
    state = (load_state(run_dir, {"m": model}, opt, rng) if resume else None) or TrainState()
    while state.step < steps:
        x = torch.from_numpy(rng.normal(size=(4, 3)).astype(np.float32))
        loss = model(x).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        state.step += 1
        state.losses.append({"step": state.step, "loss": loss.item()})
        if state.step == 3:
            save_state(run_dir, {"m": model}, opt, state, rng)
            if not resume:
                return model, state  # "killed" right after the checkpoint
    return model, state


def test_resumed_run_equals_an_uninterrupted_run(tmp_path):
    straight_full, _ = _run(6, tmp_path / "full", resume=True)  # no checkpoint yet: runs from scratch
    _run(6, tmp_path / "b", resume=False)
    resumed, s2 = _run(6, tmp_path / "b", resume=True)
    assert s2.step == 6 and [r["step"] for r in s2.losses] == list(range(1, 7))
    for a, b in zip(straight_full.parameters(), resumed.parameters()):
        assert torch.equal(a, b)


def test_damaged_checkpoint_names_its_folder(tmp_path):
    _run(6, tmp_path, resume=False)
    (tmp_path / "last" / "weights.safetensors").write_bytes(b"garbage")
    model = torch.nn.Linear(3, 2)
    with pytest.raises(InputError, match="last"):
        load_state(tmp_path, {"m": model}, torch.optim.Adam(model.parameters()), np.random.default_rng(0))
