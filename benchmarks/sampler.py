"""Sampler cost figures on the shipped (embedded) bundle and at the SALAD size (docs/performance.md).

    python benchmarks/sampler.py                 # = hyperlora bench --only sampler,salad
"""
from hyperlora_core.cli import _register, app

if __name__ == "__main__":
    _register()
    app(["bench", "--only", "sampler,salad"])
