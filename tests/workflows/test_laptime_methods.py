"""promod laptime on the circuit's own centreline as well as on the computed racing lines."""

import numpy as np
import pytest

import promod.lapsim
import promod.workflows.runs as runs
from promod.errors import ConfigError
from promod.lapsim.envelope import envelope_from_vehicle
from promod.track import builtin_names, load_track
from promod.vehicle import load_preset


def test_centreline_is_the_circuits_own_line():
    circuit, params = load_track(builtin_names()[0]), load_preset("av21")
    out = runs.lap_time_summary(circuit, params, method="centreline")
    prof = promod.lapsim.lap_time_estimate(circuit, envelope_from_vehicle(params))
    assert out["line"] == "centreline" and out["line_length_m"] == pytest.approx(circuit.length)
    assert np.isclose(out["lap_time_s"], prof.lap_time)
    # the racing line is quicker than the middle of the road
    assert runs.lap_time_summary(circuit, params, method="mincurv")["lap_time_s"] < prof.lap_time


def test_unknown_method():
    with pytest.raises(ConfigError, match="--method must be one of centreline, mincurv, elastic"):
        runs.lap_time_summary(load_track(builtin_names()[0]), load_preset("av21"), method="apex")
