"""The runs behind the CLI: one name per meaning."""

import numpy as np

import promod.lapsim
import promod.workflows.runs as runs
from promod.track import builtin_names, load_track
from promod.vehicle import load_preset


def test_lap_time_summary_is_not_the_speed_profile():
    # `lap_time_estimate` names the QSS speed profile (promod.lapsim); the CLI's figures are a summary
    assert not hasattr(runs, "lap_time_estimate")
    circuit = load_track(builtin_names()[0])
    out = runs.lap_time_summary(circuit, load_preset("av21"))
    assert isinstance(out, dict)
    assert set(out) == {"track", "line", "lap_time_s", "v_max_mps", "v_min_mps", "line_length_m"}
    est = runs.line_estimate(circuit, load_preset("av21"))
    prof = promod.lapsim.lap_time_estimate(est.line_circuit, est.envelope)
    assert np.isclose(out["lap_time_s"], prof.lap_time)
