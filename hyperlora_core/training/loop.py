"""The one training loop every stage uses: steps, progress and loss log, periodic resumable checkpoints."""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..progress import Progress, choose_mode
from ..typed_config import TypedConfig
from .state import TrainState, load_state, save_state


@dataclass(frozen=True)
class LoopConfig(TypedConfig):
    steps: int = 1000
    lr: float = 1e-4
    log_every: int = 50
    save_every: int = 250
    seed: int = 0
    grad_clip: float = 1.0
    # Learning rate held at ``lr`` until this fraction of ``steps``, then cosine-decayed to
    # ``lr * min_lr_ratio`` (warmup-free "stable then decay"); 1.0 keeps it constant. The rate is a
    # function of the step alone, so a run resumed from any checkpoint follows the same schedule.
    decay_start: float = 1.0
    min_lr_ratio: float = 0.1
    # Warm restarts (SGDR, Loshchilov & Hutter 2017): the steps split into ``cycles`` equal cycles, each
    # with the stable-then-decay shape above. A run extended from n to k·n steps with ``cycles=k`` repeats
    # the first run's schedule exactly, so its checkpoint resumes into the longer recipe unchanged.
    cycles: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.cycles, int) or self.cycles < 1 or self.steps % self.cycles:
            raise ValueError(f"LoopConfig.cycles: expected a positive int dividing steps={self.steps}, "
                             f"found {self.cycles!r}")

    def lr_at(self, step: int) -> float:
        length = self.steps // self.cycles
        if step >= self.steps:
            step = self.steps  # past the end: the last cycle's floor
            offset = length
        else:
            offset = step % length
        start = self.decay_start * length
        if offset < start or length <= start:
            return self.lr
        progress = min(1.0, (offset - start) / (length - start))
        floor = self.lr * self.min_lr_ratio
        return floor + 0.5 * (self.lr - floor) * (1.0 + math.cos(math.pi * progress))


def train_loop(
    name: str,
    run_dir: str | Path,
    modules: dict[str, torch.nn.Module],
    parameters: list[torch.nn.Parameter],
    step_fn: Callable[[np.random.Generator, int], dict[str, torch.Tensor]],
    cfg: LoopConfig,
    log: Callable[[str], None] = print,
) -> TrainState:
    """Run ``step_fn`` until ``cfg.steps``, resuming from ``run_dir/last`` when it exists.

    ``step_fn(rng, step)`` returns a dict of scalar losses with the optimised one under ``"loss"``.
    ``modules`` are what the checkpoint holds (the trained ones); frozen modules stay out of it.
    """
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    optimizer = torch.optim.Adam(parameters, lr=cfg.lr)
    state = load_state(run_dir, modules, optimizer, rng)
    if state is None:
        state = TrainState()
    elif state.step >= cfg.steps:
        log(f"[{name}] already trained to step {state.step}; nothing to do")
        return state
    else:
        log(f"[{name}] resuming from step {state.step}")
        torch.manual_seed(cfg.seed + state.step)  # dropout noise of a resumed run: fresh but deterministic
    for m in modules.values():
        m.train()
    window: list[dict[str, float]] = []
    started = time.perf_counter()
    first_step = state.step
    # On a terminal a bar shows every step; elsewhere the log lines below (rate and ETA) are the progress.
    bar = Progress(cfg.steps, name, "steps", mode="bar") if choose_mode(sys.stderr) == "bar" else None
    if bar is not None:
        bar.update(state.step)
    while state.step < cfg.steps:
        for group in optimizer.param_groups:
            group["lr"] = cfg.lr_at(state.step)
        losses = step_fn(rng, state.step)
        loss = losses["loss"]
        if not torch.isfinite(loss):
            raise FloatingPointError(f"[{name}] loss became {loss.item()} at step {state.step}")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip:
            torch.nn.utils.clip_grad_norm_(parameters, cfg.grad_clip)
        optimizer.step()
        state.step += 1
        window.append({k: float(v.detach()) for k, v in losses.items()})
        if bar is not None:
            bar.update(1, note=f"loss {window[-1]['loss']:.4f}")
        if state.step % cfg.log_every == 0 or state.step == cfg.steps:
            keys = dict.fromkeys(k for w in window for k in w)  # a term that starts mid-window is averaged where it ran
            row = {k: float(np.mean([w[k] for w in window if k in w])) for k in keys}
            row["step"] = state.step
            if cfg.decay_start < 1.0:
                row["lr"] = cfg.lr_at(state.step - 1)
            state.losses.append(row)
            rate = (state.step - first_step) / max(time.perf_counter() - started, 1e-9)
            eta = (cfg.steps - state.step) / max(rate, 1e-9)
            shown = " ".join(f"{k} {v:.4f}" for k, v in row.items() if k != "step")
            if bar is None:
                log(f"[{name}] step {state.step}/{cfg.steps} {shown} ({rate:.2f} steps/s, eta {math.ceil(eta)} s)")
            window = []
        if state.step % cfg.save_every == 0 or state.step == cfg.steps:
            save_state(run_dir, modules, optimizer, state, rng)
    if bar is not None:
        bar.close()
    for m in modules.values():
        m.eval()
    return state
