"""Resumable training state: weights (safetensors), optimizer (tensors only), step, RNG, loss log.

A run directory holds ``last/`` (overwritten atomically every ``save``) so that a killed run resumes
from its last checkpoint. The optimizer state is written with ``torch.save`` and read back with
``weights_only=True``: it contains only tensors and plain numbers.
"""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from ..errors import InputError


@dataclass
class TrainState:
    step: int = 0
    losses: list[dict] = field(default_factory=list)  # one row per logged step
    rng_state: dict | None = None


def _module_tensors(modules: dict[str, torch.nn.Module]) -> dict[str, torch.Tensor]:
    out = {}
    for prefix, module in modules.items():
        for key, value in module.state_dict().items():
            out[f"{prefix}.{key}"] = value.detach().contiguous().cpu()
    return out


def save_state(run_dir: str | os.PathLike, modules: dict[str, torch.nn.Module], optimizer: torch.optim.Optimizer,
               state: TrainState, rng: np.random.Generator) -> Path:
    """Write ``run_dir/last`` via a temporary folder and a rename, so a crash never leaves half a checkpoint."""
    run_dir = Path(run_dir)
    tmp = run_dir / "last.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_file(_module_tensors(modules), str(tmp / "weights.safetensors"))
    torch.save(optimizer.state_dict(), tmp / "optimizer.pt")
    meta = {"step": state.step, "losses": state.losses, "rng_state": rng.bit_generator.state}
    (tmp / "state.json").write_text(json.dumps(meta))
    final = run_dir / "last"
    old = run_dir / "last.old"
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def load_state(run_dir: str | os.PathLike, modules: dict[str, torch.nn.Module], optimizer: torch.optim.Optimizer,
               rng: np.random.Generator) -> TrainState | None:
    """Restore the last checkpoint into ``modules``/``optimizer``/``rng``; None when there is none."""
    last = Path(run_dir) / "last"
    if not (last / "state.json").is_file():
        return None
    try:
        tensors = load_file(str(last / "weights.safetensors"))
        opt_state = torch.load(last / "optimizer.pt", map_location="cpu", weights_only=True)
        meta = json.loads((last / "state.json").read_text())
    except Exception as exc:  # a damaged checkpoint must say where it is, not crash deep inside torch
        raise InputError(str(last), f"cannot resume from this checkpoint: {exc}") from exc
    for prefix, module in modules.items():
        sub = {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}
        missing, unexpected = module.load_state_dict(sub, strict=False)
        if missing or unexpected:
            raise InputError(str(last / "weights.safetensors"), f"checkpoint does not match model {prefix!r}",
                             expected=f"keys {sorted(module.state_dict())[:3]}...",
                             found=f"missing {missing[:3]} unexpected {unexpected[:3]}")
    optimizer.load_state_dict(opt_state)
    rng.bit_generator.state = meta["rng_state"]
    return TrainState(step=int(meta["step"]), losses=list(meta["losses"]), rng_state=meta["rng_state"])
