"""promod evaluate: where and why laps failed (JSON and map), and Suzuka's crossover end to end."""

import json

import numpy as np
import pytest
from matplotlib.lines import Line2D

from promod.evaluate.plots import driving_line_map
from promod.evaluate.promod_eval import _failure_marks, evaluate_model, lap_failures
from promod.sim.results import Failure, LapResult, Trace
from promod.track import figure_eight_circuit, save_csv


def _trace(circuit, s_end):
    s = np.linspace(0.0, s_end, 50)
    x, y, _ = circuit.to_cartesian(s, 0.0)
    zeros = np.zeros_like(s)
    cols = {name: zeros for name in Trace.__dataclass_fields__}
    return Trace(**{**cols, "t": np.linspace(0.0, 5.0, 50), "s": s, "x": x, "y": y})


@pytest.fixture(scope="module")
def eight():
    return figure_eight_circuit()


def test_lap_failures_name_kind_and_place(eight):
    laps = [
        LapResult(True, 21.0, None, float("nan"), _trace(eight, eight.length - 1.0)),
        LapResult(False, float("nan"), Failure.OFF_TRACK, 201.5, _trace(eight, 201.5)),
        LapResult(False, float("nan"), Failure.SPIN, float("nan"), _trace(eight, 40.0)),
        LapResult(False, float("nan"), Failure.NOT_STARTED, float("nan"), Trace.empty()),
    ]
    got = lap_failures(laps)
    assert got == [{"kind": "off_track", "s_m": 201.5}, {"kind": "spin", "s_m": None}]
    json.dumps(got, allow_nan=False)  # strict JSON
    marks = _failure_marks(laps)
    assert [m[0] for m in marks] == ["off_track", "spin"]
    x, y, _ = eight.to_cartesian(201.5, 0.0)
    assert marks[0][1] == 201.5 and marks[0][2:] == pytest.approx((float(x), float(y)))
    assert marks[1][1] == pytest.approx(40.0)  # unknown s: the last sample's


def test_map_marks_failures_and_zooms_on_them(eight):
    s_fail = np.array([201.0, 203.0, 604.0])
    x, y, _ = eight.to_cartesian(s_fail, 1.0)
    marks = [("off_track", s, xx, yy) for s, xx, yy in zip(s_fail[:2], x[:2], y[:2], strict=True)]
    marks.append(("spin", s_fail[2], x[2], y[2]))
    path = np.column_stack(eight.to_cartesian(np.linspace(0, 300, 300), 0.0)[:2])
    corners = np.array([100.0, 400.0])  # neither shows the crossing at the origin
    fig = driving_line_map(eight, [path], labels=["lap"], corners=corners, zoom=40.0, failures=marks)
    titles = [ax.get_title() for ax in fig.axes]
    extra = [t for t in titles if t.startswith("failures near s ≈")]
    assert len(extra) == 1  # both passes of the crossing are one place on the map
    overview = fig.axes[0]
    legend = [t.get_text() for t in overview.get_legend().get_texts()]
    assert "failed: off_track (2)" in legend and "failed: spin (1)" in legend
    marked = [ln for ln in overview.lines if isinstance(ln, Line2D) and ln.get_marker() == "X"]
    assert len(marked) == 1 and marked[0].get_xydata().shape == (2, 2)
    bare = driving_line_map(eight, [path], corners=corners, zoom=40.0)
    assert len(bare.axes) == len(fig.axes) - 1


def _evaluate(tmp_path, track_file, track, *, laps, preset="av21", demo_laps=10, report=None):
    from promod.model.library import resolve_model
    from promod.workflows.record_demos import generate_demonstrations

    demos = tmp_path / "demos"
    generate_demonstrations(demos, drivers=["smooth"], tracks=[str(track_file)], laps=demo_laps)
    return evaluate_model(
        resolve_model(None),
        demos,
        tracks=[track],
        laps=laps,
        track_files=[str(track_file)],
        preset=preset,
        report=report,
    )[track]


@pytest.mark.slow
def test_failures_in_json_and_report(tmp_path):
    """ProMoD trained for the AV-21 drives a cup car on halvorsund: it leaves the track at the
    first corner, and says where, in the JSON and on the report's map."""
    from promod.track import builtin

    circuit = builtin("halvorsund")
    track_file = save_csv(circuit, tmp_path / "halvorsund.csv")
    row = _evaluate(
        tmp_path, track_file, "halvorsund", laps=4, preset="cup_car", demo_laps=3, report=tmp_path / "report"
    )
    assert row["failures"] and len(row["failures"]) == round(4 * (1 - row["completed_pct"] / 100))
    for f in row["failures"]:
        assert set(f) == {"kind", "s_m"} and f["kind"] in {k.name.lower() for k in Failure}
        assert 0.0 <= f["s_m"] < circuit.length
    saved = json.loads((tmp_path / "report" / "evaluation.json").read_text())
    assert saved["halvorsund"]["failures"] == row["failures"]
    html = (tmp_path / "report" / "report.html").read_text()
    assert "failure places marked" in html and "off_track ×" in html


@pytest.mark.slow
def test_suzuka_crossover_completes(tmp_path, shared_tracks):
    """The shipped ProMoD on Suzuka with the target of 10 smooth laps: it failed 15 of 16 laps
    at the crossover (s ≈ 2520-2574 and 4849-4998 m), the lap's aims projected onto the bridge's
    other level; following s continuously, all complete."""
    track_file = next(p for p in shared_tracks if p.stem == "Suzuka")
    row = _evaluate(tmp_path, track_file, "Suzuka", laps=16)
    assert row["completed_pct"] >= 90.0, row["failures"]
    assert not [f for f in row["failures"] if 2400 < (f["s_m"] or 0) < 2700 or 4800 < (f["s_m"] or 0) < 5050]
