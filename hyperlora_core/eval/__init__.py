"""Evaluation of stylized motion (docs/design.md §2 ``hyperlora_core/eval``, §6 numbers to beat).

* :mod:`.metrics` -- the T2M / HumanML3D evaluation statistics on embeddings: FID, Diversity,
  R-Precision, MM Dist (matching score), top-k accuracy and the 95 % confidence interval over
  repetitions. numpy/scipy only.
* :mod:`.classifier` -- SMooDi's style classifier (the SRA metric's judge), its predict helper,
  our safetensors save/load and the loader of SMooDi's published ``torch.save`` weights.
* :mod:`.classifier_train` -- training that classifier on a 100STYLE-layout directory with a
  deterministic per-style held-out split, reporting its own held-out accuracy.

Submodules are imported on use so that ``metrics`` stays importable without torch.
"""
