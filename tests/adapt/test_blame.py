"""What a failure after a completed lap takes back (`_blame`) and which sampled failures are adapted."""

from promod.adapt.process import _blame, _sample_failures
from promod.sim.results import Failure


def _pending(info, scaled=(), envelope=()):
    return {"corners": list(scaled), "factors": [1.03] * len(scaled), "envelope": list(envelope)}


def test_a_scaling_is_blamed_only_from_its_straight_to_the_next_corner(info):
    c = info.corners[1]
    nxt = info.corners[2]
    pending = _pending(info, scaled=[c.index])
    on_straight = 0.5 * (c.apex_s + c.next_brake_s)
    assert _blame(pending, c, on_straight, info)[0] == [c.index]
    assert _blame(pending, nxt, nxt.apex_s, info)[0] == [c.index]  # braked off the faster straight
    before_apex = c.brake_s + 0.5 * info.ahead(c.brake_s, c.apex_s)  # the straight was not driven yet
    assert _blame(pending, c, before_apex, info) == ([], [])
    far = info.corners[4]
    assert _blame(pending, far, far.apex_s, info) == ([], [])


def test_an_envelope_fix_is_blamed_from_where_it_is_seen_to_the_next_corner(info):
    c = info.corners[2]
    pending = {**_pending(info, envelope=[c.index]), "envelope_s": [c.apex_s]}
    for k in (2, 3):
        assert _blame(pending, info.corners[k], info.corners[k].apex_s, info)[1] == [c.index]
    assert _blame(pending, c, c.apex_s - 200.0, info)[1] == [c.index]  # the move is in view
    assert _blame(pending, c, c.apex_s - 300.0, info)[1] == []
    assert _blame(pending, info.corners[5], info.corners[5].apex_s, info)[1] == []


def test_sampled_failures_give_one_lap_per_corner_most_failed_first(tau, info, synthetic_lap):
    a, b = info.corners[1], info.corners[3]
    laps = [
        synthetic_lap(tau, end_s=b.apex_s, failure=Failure.SPIN),
        synthetic_lap(tau, end_s=a.apex_s),
        synthetic_lap(tau, end_s=b.apex_s - 5.0),
        synthetic_lap(tau),
    ]
    out = _sample_failures(laps, info)
    assert [info.corner_at(lap.failure_s).index for lap in out] == [b.index, a.index]
    assert out[0].failure_s == laps[2].failure_s  # the earliest failure at the corner most failed in
    assert _sample_failures([synthetic_lap(tau)], info) == []
