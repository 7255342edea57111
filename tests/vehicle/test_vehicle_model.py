"""The single-track model: contract, twins (JIT/no-JIT, serial/parallel, 1/0.125 ms), extremes."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.errors import DataError
from promod.vehicle import N_STATE, SingleTrack, VehicleModel, VehicleParams, check_vehicle_model
from promod.vehicle import layout as L
from promod.vehicle._kernels import advance_batch, advance_batch_parallel


def test_contract_holds_for_every_preset(av21_model, lmp_model):
    for model in (av21_model, lmp_model):
        assert isinstance(model, VehicleModel)
        check_vehicle_model(model)


def test_initial_state_rolls_straight_in_a_fitting_gear(av21_model):
    v = np.array([0.0, 10.0, 30.0, 60.0, 85.0])
    s = av21_model.initial_state(v, x=np.arange(5.0), yaw=0.5)
    assert s.shape == (5, N_STATE)
    assert_allclose(s[:, L.X], np.arange(5.0))
    assert_allclose(s[:, L.YAW], 0.5)
    assert_allclose(s[:, L.OMEGA_FL] * av21_model.params.tire.radius, v)
    assert_allclose(s[:, L.OMEGA_RR] * av21_model.params.tire.radius, v)
    gears = s[:, L.GEAR]
    assert gears[0] == 1 and gears[-1] == 6 and np.all(np.diff(gears) >= 0)
    assert np.all(s[:, L.ENGINE_SPEED] < av21_model.params.powertrain.shift_up_rpm * np.pi / 30)
    # holding the speed from there: a steady straight line
    s = av21_model.initial_state(50.0)
    for _ in range(100):
        thr = np.clip(0.3 + 0.5 * (50.0 - s[0, L.VX]), 0, 1)
        s = av21_model.advance(s, [0.0, thr, 0.0], 10)
    assert abs(s[0, L.VX] - 50.0) < 0.1 and abs(s[0, L.Y]) < 1e-9 and s[0, L.GEAR] == 3


def test_protocol_properties(av21_model):
    assert av21_model.steering_ratio == 15.0
    assert av21_model.max_steer == 0.279
    assert av21_model.wheelbase == 2.9718
    assert av21_model.state_fields == L.STATE_FIELDS and av21_model.dt == 1e-3


def test_steering_is_mapped_and_limited(av21_model):
    s = av21_model.initial_state(np.full(3, 20.0))
    out = av21_model.advance(s, np.array([[1.5, 0, 0], [-100.0, 0, 0], [3.0, 0, 0]]), 1)
    assert_allclose(out[:, L.STEER_ANGLE], [0.1, -0.279, 0.2])


def test_bad_shapes_are_rejected(av21_model):
    s = av21_model.initial_state(np.full(2, 20.0))
    with pytest.raises(DataError, match=r"state must have shape \(B, 17\), got \(2, 3\)"):
        av21_model.advance(s[:, :3], np.zeros((2, 3)), 1)
    with pytest.raises(DataError, match="inputs have batch 1 but state has batch 2"):
        av21_model.advance(s, np.zeros((1, 3)), 1)
    with pytest.raises(DataError, match="n_substeps"):
        av21_model.advance(s, np.zeros((2, 3)), 1.5)
    with pytest.raises(DataError, match="speed must be finite"):
        av21_model.initial_state(-1.0)


def test_advance_into_and_parallel_kernel_match_advance(av21_model, rng):
    b = 64
    s = av21_model.initial_state(rng.uniform(0, 80, b))
    u = np.column_stack([rng.uniform(-4, 4, b), rng.uniform(0, 1, b), rng.uniform(0, 1, b) ** 4])
    ref = av21_model.advance(s, u, 50)
    out = np.empty_like(s)
    av21_model.advance_into(s, u, 50, out)
    assert_allclose(out, ref, rtol=0, atol=0)
    serial, par = np.empty_like(s), np.empty_like(s)
    advance_batch(s, u, av21_model._p, 1e-3, 50, serial)
    advance_batch_parallel(s, u, av21_model._p, 1e-3, 50, par)
    np.testing.assert_array_equal(serial, par)
    inplace = s.copy()  # out may alias state
    av21_model.advance_into(inplace, u, 50, inplace)
    np.testing.assert_array_equal(inplace, ref)


_TWIN = """
import json, numpy as np
from promod.vehicle import SingleTrack, load_preset
m = SingleTrack(load_preset("av21"))
s = m.initial_state(np.array([0.0, 30.0, 70.0]))
u = np.array([[0.0, 1.0, 0.0], [2.0, 0.6, 0.0], [-1.0, 0.0, 0.7]])
for _ in range(10):
    s = m.advance(s, u, 20)
print(json.dumps(s.tolist()))
"""


def test_no_jit_twin_gives_the_same_numbers():
    """The kernels are plain Python under NUMBA_DISABLE_JIT=1 and compute the same states."""
    runs = []
    for flag in ("0", "1"):
        env = dict(os.environ, NUMBA_DISABLE_JIT=flag)
        out = subprocess.run(
            [sys.executable, "-c", _TWIN], env=env, capture_output=True, text=True, check=True, timeout=120
        )
        runs.append(np.array(json.loads(out.stdout)))
    assert np.all(np.isfinite(runs[0]))
    # same IEEE operations in the same order; libm vs LLVM intrinsics may differ in the last ulp
    assert_allclose(runs[1], runs[0], rtol=1e-9, atol=1e-9)


def test_1ms_matches_a_fine_step_reference(av21):
    """Launch with steering, a sinusoidal slalom and a braked turn: 1 ms vs 0.125 ms."""

    def run(dt):
        m = SingleTrack(av21, dt=dt)
        s = m.initial_state(np.array([0.0, 30.0, 60.0]))
        n = round(0.01 / dt)
        for k in range(400):
            t = k * 0.01
            u = np.array(
                [
                    [0.5 * np.sin(t), 1.0, 0.0],
                    [np.sin(1.5 * t), 0.7, 0.0],
                    [0.3 * np.sin(2 * t), 0.0, 0.3 if t > 3.0 else 0.0],
                ]
            )
            s = m.advance(s, u, n)
        return s

    coarse, fine = run(1e-3), run(1.25e-4)
    pos_err = np.hypot(*(coarse[:, :2] - fine[:, :2]).T)
    path = np.array([60.0, 120.0, 200.0])  # m, rough distance each car covers
    assert np.all(pos_err < 0.005 * path), pos_err  # < 0.5 % of the distance driven
    assert_allclose(coarse[:, L.VX], fine[:, L.VX], rtol=0.01)
    assert_allclose(coarse[:, L.R], fine[:, L.R], atol=0.01)


def test_standstill_braking_stays_put_and_launch_is_traction_controlled(av21_model):
    s = av21_model.initial_state(np.zeros(3))
    u = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [3.0, 1.0, 1.0]])
    for _ in range(100):
        s = av21_model.advance(s, u, 10)
    assert np.all(np.isfinite(s))
    assert_allclose(s[0, [L.X, L.Y, L.VX, L.VY, L.R, L.OMEGA_RL]], 0.0, atol=1e-9)
    # full throttle for 1 s: gear 1 → 2, slip held near the TC target, ~1 g
    assert 8.0 < s[1, L.VX] < 12.0 and s[1, L.GEAR] == 1
    slip = s[1, L.OMEGA_RL] * av21_model.params.tire.radius / s[1, L.VX] - 1
    tc = av21_model.params.traction_control
    assert tc.slip_target - 0.01 < slip < tc.slip_target + tc.slip_band
    assert s[1, L.TC_FACTOR] < 1.0  # the cut is active
    assert s[2, L.VX] < 0.5  # both pedals: the brake holds


def test_without_traction_control_the_rear_wheels_spin_up(av21):
    d = av21.model_dump()
    d["traction_control"]["enabled"] = False
    m = SingleTrack(VehicleParams.model_validate(d))
    s = m.initial_state(0.0)
    for _ in range(50):
        s = m.advance(s, [0.0, 1.0, 0.0], 10)
    slip = (s[0, L.OMEGA_RL] * av21.tire.radius - s[0, L.VX]) / max(s[0, L.VX], 2.0)
    assert slip > 1.0 and s[0, L.TC_FACTOR] == 1.0


def test_gears_shift_up_under_full_throttle(av21_model):
    s = av21_model.initial_state(5.0)
    gears, rpm = [], []
    for _ in range(200):  # 40 s
        s = av21_model.advance(s, [0.0, 1.0, 0.0], 200)
        gears.append(s[0, L.GEAR])
        rpm.append(s[0, L.ENGINE_SPEED] * 30 / np.pi)
    assert np.all(np.diff(gears) >= 0) and gears[-1] == 6
    assert max(rpm) < av21_model.params.powertrain.rev_limit_rpm


def test_full_pedal_locks_wheels_and_locked_fronts_do_not_steer(av21_model):
    s = av21_model.initial_state(np.full(2, 80.0))
    u = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.6]])
    for _ in range(50):
        s = av21_model.advance(s, u, 10)
    assert np.any(s[0, L.OMEGA_FL : L.OMEGA_RR + 1] == 0.0)  # full pedal: locked
    assert np.all(s[1, L.OMEGA_FL : L.OMEGA_RR + 1] > 0.9 * s[1, L.VX] / 0.3118)  # 0.6: rolling
    # at 40 m/s: steer hard with the fronts locked vs rolling
    s = av21_model.initial_state(np.full(2, 40.0))
    u = np.array([[3.0, 0.0, 1.0], [3.0, 0.0, 0.0]])
    for _ in range(15):
        s = av21_model.advance(s, u, 10)
    assert s[0, L.OMEGA_FL] == 0.0
    assert abs(s[0, L.AY]) < 0.35 * abs(s[1, L.AY])  # locking costs the steering


def test_long_random_runs_stay_finite(av21_model, rng):
    """60 s of random inputs for 32 cars (spins, lock-ups, standstills) never give NaN."""
    b = 32
    s = av21_model.initial_state(rng.uniform(0, 90, b))
    for k in range(3000):
        if k % 25 == 0:
            u = np.column_stack([rng.uniform(-5, 5, b), rng.uniform(0, 1, b), rng.uniform(0, 1, b) ** 2])
        s = av21_model.advance(s, u, 20)
    assert np.all(np.isfinite(s))
    assert np.all(np.abs(s[:, L.VX]) < 120)


def test_non_finite_input_shows_as_non_finite_state(av21_model):
    s = av21_model.initial_state(np.full(2, 30.0))
    out = av21_model.advance(s, np.array([[np.nan, 0.5, 0.0], [0.0, 0.5, 0.0]]), 5)
    assert not np.all(np.isfinite(out[0])) and np.all(np.isfinite(out[1]))


class _Broken(SingleTrack):
    """A model that breaks one promise, to show that the checker bites."""

    def __init__(self, params, flaw):
        super().__init__(params)
        self.flaw = flaw

    def advance(self, state, inputs, n_substeps):
        out = super().advance(state, inputs, n_substeps)
        if self.flaw == "nan" and np.any(np.asarray(inputs)[:, 2] >= 1.0):
            out[:, L.VX] = np.nan
        if self.flaw == "mutate":
            state[:, L.X] += 1.0
        return out


@pytest.mark.parametrize(
    ("flaw", "message"),
    [
        ("nan", "non-finite state under extreme inputs"),
        ("mutate", "advance modified its input state"),
    ],
)
def test_checker_catches_broken_models(av21, flaw, message):
    from promod.errors import ModelError

    with pytest.raises(ModelError, match=message):
        check_vehicle_model(_Broken(av21, flaw))


def test_parallel_model_gives_the_serial_numbers(av21, rng):
    serial, par = SingleTrack(av21), SingleTrack(av21, parallel=True)
    s = serial.initial_state(rng.uniform(0, 80, 96))
    u = np.column_stack([rng.uniform(-3, 3, 96), rng.uniform(0, 1, 96), np.zeros(96)])
    np.testing.assert_array_equal(serial.advance(s, u, 30), par.advance(s, u, 30))
    with pytest.raises(DataError, match="dt must be"):
        SingleTrack(av21, dt=2e-3)
