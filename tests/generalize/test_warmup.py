"""The warm-up schedule, without driving: a lap is a function of the envelope share."""

import numpy as np
import pytest

from promod.errors import ConfigError
from promod.generalize.warmup import WarmUpSchedule, run_schedule


def _shares(result):
    return [round(lap.envelope_fraction, 4) for lap in result.laps]


def test_grows_on_success_up_to_the_ceiling_and_stops_when_laps_stop_improving():
    sched = WarmUpSchedule(start=0.85, step=0.03, ceiling=0.95, patience=2)
    result = run_schedule(sched, lambda f: (True, 100.0 / f))
    assert _shares(result) == [0.85, 0.88, 0.91, 0.94, 0.95, 0.95, 0.95]
    assert result.fraction == pytest.approx(0.95)
    assert result.completed == len(result.laps)


def test_steps_back_after_a_failure_and_never_returns_there():
    sched = WarmUpSchedule(start=0.85, step=0.03, back=0.06, ceiling=1.0, patience=2, max_laps=20)
    result = run_schedule(sched, lambda f: (f < 0.9, 100.0 / f))
    shares = _shares(result)
    assert shares[:4] == [0.85, 0.88, 0.91, 0.85]  # 0.91 failed: back by 0.06
    assert not result.laps[2].completed
    assert max(shares[3:]) < 0.91  # growth stops short of the failed share
    assert result.fraction < 0.9 and result.fraction == pytest.approx(max(s for s in shares if s < 0.9))


def test_stops_when_laps_stop_improving():
    sched = WarmUpSchedule(patience=3)
    result = run_schedule(sched, lambda f: (True, 90.0))  # faster shares give nothing
    assert len(result.laps) == 4  # the first lap, then three without improvement
    assert result.fraction == pytest.approx(sched.start + sched.step)  # as fast: the higher share is kept


def test_keeps_the_highest_clean_share_unless_its_laps_are_slower_than_the_scatter():
    sched = WarmUpSchedule(start=0.88, step=0.03, ceiling=0.946, patience=2)
    noisy = {0.88: 94.85, 0.91: 94.69, 0.94: 92.84, 0.946: 93.0}  # Hockenheim's warm-up: one lap's luck
    result = run_schedule(sched, lambda f: (True, noisy[round(f, 3)]))
    assert result.fraction == pytest.approx(0.946)
    sliding = {0.88: 94.85, 0.91: 94.69, 0.94: 92.84, 0.946: 94.0}  # 1.2 % slower: the car slides there
    assert run_schedule(sched, lambda f: (True, sliding[round(f, 3)])).fraction == pytest.approx(0.94)


def test_keeps_stepping_back_until_a_lap_completes_and_stops_at_max_laps():
    sched = WarmUpSchedule(start=0.85, back=0.05, floor=0.7, max_laps=6)
    result = run_schedule(sched, lambda f: (f < 0.72, 120.0 / f))
    assert _shares(result)[:4] == [0.85, 0.8, 0.75, 0.7]
    assert result.laps[3].completed and result.fraction == pytest.approx(0.7)
    never = run_schedule(sched, lambda f: (False, np.nan))
    assert len(never.laps) == 6 and never.completed == 0 and never.fraction == sched.floor


def test_a_schedule_is_validated():
    with pytest.raises(ConfigError):
        WarmUpSchedule(start=0.5, floor=0.6)
    with pytest.raises(ConfigError):
        WarmUpSchedule(step=0.0)


def test_progress_sees_every_lap_as_it_is_recorded():
    seen = []
    sched = WarmUpSchedule(start=0.85, step=0.03, ceiling=0.95, patience=2)
    result = run_schedule(sched, lambda f: (f < 0.9, 100.0 / f), seen.append)
    assert seen == result.laps
    assert [lap.completed for lap in seen] == [True, True, False] + [True] * (len(seen) - 3)
    assert np.isnan(seen[2].lap_time_s)
