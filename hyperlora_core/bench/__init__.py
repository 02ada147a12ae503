"""Benchmarks (docs/performance.md): scripts that measure and print, never timed tests.

Every timing is a ratio measured side by side in one process run — the variants are interleaved,
repetition by repetition, and the figure is the median of the per-repetition ratios with its
interquartile spread — so the shared machine's noise cancels. Each figure is one JSON line.
"""
