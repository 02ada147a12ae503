"""``hyperlora report``: one self-contained HTML page of a run, checked as text and in headless Chromium.

The run is synthetic (shards written with the shard writer, smooth random joints): no Ray, no model.
"""
from __future__ import annotations

import base64
import io
import os
import re
import shutil
import subprocess
import uuid
from html.parser import HTMLParser
from pathlib import Path

import fsspec
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from hyperlora_core.cli import _register, app
from hyperlora_core.fileio import write_json
from hyperlora_core.shards.write import (build_errors_table, build_shard_table, errors_url, shard_url,
                                            write_table_atomic)
from schemas import METRIC_COLUMNS
from schemas.clip_shard import SCORE_COLUMNS
from schemas.manifest import MANIFEST_VERSION, manifest_problem

_register()
runner = CliRunner()

FRAMES = 40  # previews draw every 2nd frame: 20 GIF frames
MODEL_HASH = "model-hash-5e1f0c"
ERROR_TEXT = "decoder produced NaN <b>&</b>"
# style -> prompts it was sampled for (2 variants each): 4 previews for the first three, 2 for Proud
PLAN = {"Chicken": ("p0", "p1", "p2"), "Zombie": ("p0", "p1", "p2"), "Proud": ("p0",), None: ("p0", "p1")}
PREVIEWS = {"Chicken": 4, "Zombie": 4, "Proud": 2, "(none)": 4}


def _row(i: int, joints: np.ndarray, style: str | None, prompt: str, variant: int) -> dict:
    rng = np.random.default_rng(i)
    row = {"clip_id": i, "name": f"clip_{i:03d}", "job": "augment", "prompt_id": prompt,
           "prompt": f"a person walks ({prompt})", "style_id": f"ref_{style}" if style else None,
           "style_label": style, "variant": variant, "seed": 100 + i, "length": len(joints), "fps": 20.0,
           "style_embedding": rng.normal(size=16).astype(np.float32) if style else None,
           "generated_style_embedding": rng.normal(size=16).astype(np.float32),
           "joints": joints.astype(np.float32), "sampler": {"steps": 20}, "model_hash": MODEL_HASH}
    row.update({m: float(rng.uniform()) for m in METRIC_COLUMNS})
    row["style_similarity"] = float(rng.uniform(-1, 1)) if style else None
    # variant 0 is recognised as its reference's style, variant 1 is not: 50% per style
    row.update(style_pred_label=(style if variant == 0 else "Other") if style else "Chicken",
               style_pred_prob=float(rng.uniform(0.5, 1.0)), style_ref_prob=float(rng.uniform()) if style else None,
               text_match_distance=float(rng.uniform(0.0, 3.0)), scorer_hash="scorer-hash")
    return row


def _manifest(rows: int) -> dict:
    doc = {"schema_version": MANIFEST_VERSION, "job": "augment", "config": {"prompts": "embedded",
           "sampler": {"steps": 20, "w_text": 7.5}}, "model_hash": MODEL_HASH, "code_version": "0.1.0",
           "counts": {"planned": rows + 1, "written": rows, "errors": 1, "shards": 2, "shards_skipped": 0},
           "timings": {"plan_s": 0.1, "sample_s": 12.5}, "clips_per_s": 1.52}
    assert manifest_problem(doc) is None
    return doc


def _write_run(out: str, synthetic_joints) -> int:
    items = [(s, p, v) for s, prompts in PLAN.items() for p in prompts for v in (0, 1)]
    rows = [_row(i, synthetic_joints(i, frames=FRAMES), *item) for i, item in enumerate(items)]
    half = len(rows) // 2
    write_table_atomic(build_shard_table(rows[:half]), shard_url(out, 0))
    write_table_atomic(build_shard_table(rows[half:]), shard_url(out, 1))
    failed = {"clip_id": 900, "name": "clip_err_900", "job": "augment", "prompt_id": "p2", "style_id": "ref_Proud",
              "variant": 0, "seed": 7, "stage": "decode", "error": ERROR_TEXT}
    write_table_atomic(build_errors_table([failed]), errors_url(out, 1))
    write_json(f"{out}/plan.json", {"planned": len(rows) + 1, "shards": 2})
    write_json(f"{out}/manifest.json", _manifest(len(rows)))
    return len(rows)


class _Page(HTMLParser):
    """The parts of a report page the tests look at: style sections with their images, rows by class."""

    def __init__(self) -> None:
        super().__init__()
        self.sections: list[tuple[str, list[str]]] = []  # (data-style, img srcs)
        self.classes: dict[str, int] = {}
        self.tags: dict[str, int] = {}
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags[tag] = self.tags.get(tag, 0) + 1
        for c in (a.get("class") or "").split():
            self.classes[c] = self.classes.get(c, 0) + 1
        if tag == "section" and "style" in (a.get("class") or "").split():
            self.sections.append((a["data-style"], []))
        if tag == "img" and self.sections:
            self.sections[-1][1].append(a["src"])
        self.links += [v for k, v in attrs if k in ("src", "href") and v is not None]


@pytest.fixture(scope="module")
def report(tmp_path_factory, synthetic_joints):
    """(output folder, page text) of a run of 4 style groups, 18 clips in 2 shards and one error row."""
    out = tmp_path_factory.mktemp("report") / "run"
    _write_run(str(out), synthetic_joints)
    result = runner.invoke(app, ["report", str(out)])
    assert result.exit_code == 0, result.output
    assert f"wrote {out}/report.html" in result.output
    return out, (out / "report.html").read_text(encoding="utf-8")


def test_the_page_has_counts_manifest_a_section_per_style_and_the_errors(report):
    _, text = report
    page = _Page()
    page.feed(text)
    assert [s for s, _ in page.sections] == ["Chicken", "Proud", "Zombie", "(none)"]
    assert {s: len(imgs) for s, imgs in page.sections} == PREVIEWS
    srcs = [src for _, imgs in page.sections for src in imgs]
    assert all(src.startswith("data:image/gif;base64,") for src in srcs)
    with Image.open(io.BytesIO(base64.b64decode(srcs[0].split(",", 1)[1]))) as gif:
        assert gif.size == (160, 160) and gif.n_frames == FRAMES // 2
    for what, n in (("clips", 18), ("styles", 3), ("prompts", 3), ("errors", 1), ("planned", 19)):
        assert re.search(rf'id="count-{what}"><b>{n}</b>', text), what
    assert MODEL_HASH in text and "sampler.w_text" in text and "clips_per_s" in text and "1.52" in text
    assert page.classes.get("error-row") == 1 and "clip_err_900" in text
    assert "decoder produced NaN &lt;b&gt;&amp;&lt;/b&gt;" in text and ERROR_TEXT not in text  # escaped
    assert page.classes.get("hist") == len(METRIC_COLUMNS) + len(SCORE_COLUMNS)
    assert page.classes.get("scorer-row") == 4 and text.count("50.0% of 6") == 2 and "50.0% of 2" in text
    # self-contained: nothing to fetch (every src is a data URI, no URL anywhere, no external CSS/JS)
    assert all(link.startswith("data:") for link in page.links), page.links[:3]
    assert "://" not in text and "@import" not in text and "<link" not in text


def test_a_folder_without_shards_is_one_error_line(tmp_path):
    (tmp_path / "empty").mkdir()
    result = runner.invoke(app, ["report", str(tmp_path / "empty")])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert lines == [f"error: {tmp_path}/empty/shards: no shards; expected shard-*.parquet files of a pipeline "
                     "output; found none"], result.output
    assert not (tmp_path / "empty" / "report.html").exists()


def test_an_output_on_a_url_needs_html_and_is_reported_with_it(tmp_path, synthetic_joints):
    url = f"memory://report-{uuid.uuid4().hex}"
    try:
        _write_run(url, synthetic_joints)
        refused = runner.invoke(app, ["report", url])
        written = runner.invoke(app, ["report", url, "--html", str(tmp_path / "r.html"), "--clips", "1"])
    finally:
        fs, path = fsspec.core.url_to_fs(url)
        fs.rm(path, recursive=True)
    assert refused.exit_code == 1 and "--html" in refused.output and "Traceback" not in refused.output
    assert written.exit_code == 0, written.output
    assert (tmp_path / "r.html").read_text(encoding="utf-8").count("data:image/gif;base64,") == len(PREVIEWS)


# ---- in a browser ------------------------------------------------------------------------------------
def _chromium() -> str:
    found = next(filter(None, map(shutil.which, ("chromium", "chromium-browser", "google-chrome"))), None)
    if found is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not on PATH in CI; .ci/run installs it (apt-get install chromium)")
        pytest.skip("chromium is not on PATH (apt-get install chromium); the browser check of the report is skipped")
    return found


def _browse(page: Path, profile: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [_chromium(), "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
           f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0", *args, page.resolve().as_uri()]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def _page_errors(stderr: str) -> list[str]:
    """Chromium's log lines of messages the page wrote to the console, uncaught exceptions included."""
    return [line for line in stderr.splitlines() if "CONSOLE" in line or "Uncaught" in line]


def test_chromium_runs_the_page_without_errors_and_draws_it(report, tmp_path):
    out, _ = report
    planted = tmp_path / "planted.html"  # the check itself: a page with an error must be caught
    planted.write_text("<!DOCTYPE html><html><body><p>x</p><script>undefinedFunction();</script></body></html>")
    assert any("undefinedFunction" in line for line in _page_errors(_browse(planted, tmp_path / "p0",
                                                                              "--dump-dom").stderr))

    dumped = _browse(out / "report.html", tmp_path / "p1", "--dump-dom")
    assert _page_errors(dumped.stderr) == []
    dom = dumped.stdout
    assert 'data-ready="1"' in dom  # the script ran to its end
    for style in PREVIEWS:  # it filled the filter with one option per style section
        assert f'<option value="{style}">{style}</option>' in dom
    assert f"{sum(PREVIEWS.values())} previews shown" in dom

    shot = tmp_path / "shot.png"
    shown = _browse(out / "report.html", tmp_path / "p2", f"--screenshot={shot}", "--window-size=1280,2000",
                    "--hide-scrollbars")
    assert _page_errors(shown.stderr) == []
    with Image.open(shot) as img:
        pixels = np.asarray(img.convert("RGB"))
    assert pixels.shape == (2000, 1280, 3)
    colours = np.unique(pixels.reshape(-1, 3)[::7], axis=0)
    assert len(colours) > 20, f"{len(colours)} colours: a blank page?"
    assert (pixels < 240).any(axis=-1).mean() > 0.02, "the screenshot is nearly all white"
