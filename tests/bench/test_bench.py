"""The benchmarks run end to end at toy sizes and print one well-formed JSON line per figure (no timing asserted)."""
from __future__ import annotations

import json

from typer.testing import CliRunner

from hyperlora_core.bench.timing import interleaved, paired_ratio
from hyperlora_core.cli import _register, app

_register()


def test_variants_are_interleaved_and_ratios_are_paired_per_repetition():
    calls = []
    interleaved({"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}, reps=2, warmup=1)
    assert calls == ["a", "b", "a", "b", "a", "b"]
    assert paired_ratio([2.0, 4.0, 6.0], [1.0, 1.0, 3.0]) == {"median": 2.0, "p25": 2.0, "p75": 3.0}
    assert paired_ratio([3.0], [2.0], num_scale=3, den_scale=2) == {"median": 1.0, "p25": 1.0, "p75": 1.0}


def test_the_sampler_and_estimate_suites_print_every_figure():
    result = CliRunner().invoke(app, ["bench", "--only", "sampler,estimate", "--clips", "2", "--frames", "16",
                                      "--steps", "2", "--reps", "1"])
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in result.output.splitlines() if line.startswith("{")]
    figures = [r["figure"] for r in rows]
    assert figures == ["stylized_per_row_over_unstylized", "stylized_batch_over_unstylized_batch",
                       "guided_over_unguided", "embedded_guidance_over_unguided", "reference_way_over_tables",
                       "flops_per_clip",
                       "achieved_over_matmul_peak", "full_job_h100_estimate", "full_job_h100_estimate"]
    flops = rows[5]
    assert flops["guided"] > flops["stylized"] > 0, "guidance adds the style encoder's backward pass"
    assert all(r["estimate"] is True and r["h100_hours"] > 0 for r in rows[7:])
    assert rows[3]["ratio"]["p25"] <= rows[3]["ratio"]["median"] <= rows[3]["ratio"]["p75"]
    assert rows[3]["ratio"]["median"] > 1, "the VAE round trips and their backward cost time"


def test_an_unknown_suite_is_refused_naming_the_choices():
    result = CliRunner().invoke(app, ["bench", "--only", "gpu"])
    assert result.exit_code == 2 and "unknown suite(s) gpu; expected some of sampler, salad, pipeline, estimate" \
        in result.output
