"""Simulated laps as demonstration rows, and back out of a dataset."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from promod.data import Dataset, lap_records_from_sim, write_dataset
from promod.sim import Failure, LapResult, SimResult, Trace
from promod.sim.results import TRACE_FIELDS


def trace(t0: float, n: int, gear: float = 3.0) -> Trace:
    t = t0 + 0.02 * np.arange(n)
    arrays = {f: np.sin(t + i) for i, f in enumerate(TRACE_FIELDS)}
    arrays.update(t=t, s=40.0 * t, throttle=np.full(n, 0.7), brake=np.zeros(n), gear=np.full(n, gear))
    arrays["ax"] = np.full(n, np.nan)  # a model without accelerations
    return Trace(**arrays)


@pytest.fixture
def result() -> SimResult:
    ok = LapResult(True, 20.0, None, np.nan, trace(0.004, 1000))
    crash = LapResult(False, np.nan, Failure.OFF_TRACK, 312.5, trace(0.011, 300, gear=np.nan))
    never = LapResult(False, np.nan, Failure.NOT_STARTED, np.nan, Trace.empty())
    return SimResult(laps=((ok, ok), (crash, never)), control_hz=50.0)


def test_records_from_sim(result, circle, tmp_path):
    recs = lap_records_from_sim(
        result, session="run1", driver=["pro", "rookie"], track=circle, vehicle="av21", setup_id="base"
    )
    assert [(r.session, r.driver, r.lap, r.completed) for r in recs] == [
        ("run1-000", "pro", 0, True),
        ("run1-000", "pro", 1, True),
        ("run1-001", "rookie", 0, False),
    ]
    assert recs[0].lap_time == 20.0 and np.isnan(recs[2].lap_time)
    assert recs[0].track == "circle" and recs[0].track_length == pytest.approx(circle.length)
    path = write_dataset(tmp_path / "ds", recs, {"seeds": [1], "vehicle": "av21", "setup": "base"})
    back = Dataset.open(path).laps(driver="rookie")[0]
    src = result[1][0].trace
    for f in TRACE_FIELDS:
        if f != "sideslip":
            assert_array_equal(back.samples[f], getattr(src, f), err_msg=f)
    assert np.all(np.isnan(back.gear)) and not back.gap.any()


def test_one_car_keeps_the_session_name(result, circle):
    single = SimResult(laps=result.laps[:1], control_hz=50.0)
    recs = lap_records_from_sim(single, session="run1", driver="pro", track="circle", vehicle="av21", setup_id="base")
    assert {r.session for r in recs} == {"run1"} and np.isnan(recs[0].track_length)


def test_driver_count_must_match(result):
    with pytest.raises(ValueError, match="1 driver names for 2 cars"):
        lap_records_from_sim(result, session="r", driver=["pro"], track="c", vehicle="v", setup_id="s")
