"""FLOP-based H100 estimate of the full HumanML3D × 100STYLE job (docs/performance.md).

    python benchmarks/estimate.py                # = hyperlora bench --only estimate
"""
from hyperlora_core.cli import _register, app

if __name__ == "__main__":
    _register()
    app(["bench", "--only", "estimate"])
