"""Ray end to end vs in process (>= 200 clips), plan growth, peak memory (docs/performance.md).

    python benchmarks/pipeline.py                # = hyperlora bench --only pipeline
"""
from hyperlora_core.cli import _register, app

if __name__ == "__main__":
    _register()
    app(["bench", "--only", "pipeline"])
