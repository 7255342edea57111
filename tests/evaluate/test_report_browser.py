"""The HTML report in a real browser (headless Chromium): every image loads, no console error,
a screenshot that is not blank; the demo's summary.json is strict JSON.

Skips with a message where Chromium is not installed (`apt-get install chromium`; .ci/run
installs it).
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from chromium_check import assert_page_ok, chromium
from matplotlib.figure import Figure

from promod.evaluate.report import Report

EXE = chromium()
needs_chromium = pytest.mark.skipif(
    EXE is None,
    reason="headless Chromium is not installed (Debian: "
    "apt-get install -y chromium); the browser check of the report is skipped",
)


def _strict_json(path: Path):
    def refuse(token):
        raise AssertionError(f"{path}: non-strict JSON token {token}")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=refuse)


def _small_report(path: Path) -> Path:
    rep = Report("a small report")
    rep.paragraph("Two figures and a table, as the demo writes them.")
    for k in (1, 2):
        fig = Figure(figsize=(4, 3))
        ax = fig.add_subplot()
        x = np.linspace(0, 6, 100)
        ax.plot(x, np.sin(k * x))
        rep.figure(fig, alt=f"figure {k}", caption=f"sin({k}x): look at the period.")
    rep.table(["a", "b"], [[1, 2.5], ["x", float("nan")]])
    return rep.write(path)


@needs_chromium
def test_small_report_in_chromium(tmp_path):
    res = assert_page_ok(_small_report(tmp_path / "report.html"), EXE, min_images=2)
    assert res["figcaptions"] == 2


@needs_chromium
def test_the_check_sees_a_broken_image_and_a_console_error(tmp_path):
    page = tmp_path / "bad.html"
    page.write_text(
        "<!DOCTYPE html><html><head><title>bad</title></head><body><h1>bad</h1>"
        "<img alt='broken' src='data:image/png;base64,AAAA'>"
        "<script>console.error('boom')</script></body></html>"
    )
    with pytest.raises(AssertionError, match="broken"):
        assert_page_ok(page, EXE)
    page.write_text(
        "<!DOCTYPE html><html><head><title>bad</title></head><body><h1>text</h1>"
        "<script>console.error('boom')</script></body></html>"
    )
    with pytest.raises(AssertionError, match="boom"):
        assert_page_ok(page, EXE, min_images=0)


def test_strict_json_check_refuses_nan(tmp_path):
    p = tmp_path / "s.json"
    p.write_text('{"a": NaN}')
    with pytest.raises(AssertionError, match="NaN"):
        _strict_json(p)


@pytest.mark.slow
def test_the_demo_report_in_chromium(tmp_path):
    """The real main job (minutes): its report in the browser, its summary strict JSON with the
    story contract."""
    out = tmp_path / "demo_out"
    env = os.environ | {"MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-c", "from promod.cli import main; main()", "demo", "--out", str(out), "--json"]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1200, check=False)
    assert res.returncode == 0, res.stderr[-3000:]
    summary = _strict_json(out / "summary.json")
    assert json.loads(res.stdout) == summary  # --json prints the summary, nothing else
    story = summary["story"]
    assert set(story) == {
        "track",
        "in_training",
        "warmup_laps",
        "first_complete_iteration",
        "final_completed_pct",
        "final_lap_time_ratio",
    }
    assert story["in_training"] is False and story["warmup_laps"] >= 1
    assert story["final_completed_pct"] >= 95.0
    assert math.isfinite(story["final_lap_time_ratio"])
    if EXE is None:
        pytest.skip("headless Chromium is not installed: the summary was checked, the page not")
    assert_page_ok(out / "report.html", EXE, min_images=8)
