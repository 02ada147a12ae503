"""Evaluation of stylized motion (docs/design.md §2 ``hyperlora_core/eval``, §8 the protocol).

* :mod:`.metrics` -- the T2M / HumanML3D evaluation statistics on embeddings: FID, Diversity,
  R-Precision, MM Dist (matching score), top-k accuracy and the 95 % confidence interval over
  repetitions. numpy/scipy only.
* :mod:`.protocol`, :mod:`.run`, :mod:`.report` -- the paper's table rows as pipeline jobs, the command
  that runs them, and the report.
* :mod:`.classifier_train`, :mod:`.evaluator_train`, :mod:`.scorer_recipe`, :mod:`.assets` -- training the
  judges (the models themselves are :mod:`hyperlora_core.judges`).
* :mod:`.ladder` -- the style ladder of docs/fidelity.md.

Submodules are imported on use so that ``metrics`` stays importable without torch.
"""
