"""QSS speed profile against analytic cases, scipy integration and an unrolled open run."""

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from promod.lapsim.envelope import Envelope
from promod.lapsim.qss import lap_time_estimate, lateral_limit, speed_profile
from promod.track import circle_circuit

G, MU, MASS, RHO = 9.81, 1.6, 790.0, 1.225


def downforce_envelope(*, cla=1.83, cda=0.8581, power=353e3, dv=0.05, v_max=110.0) -> Envelope:
    """AV-21-like point-mass envelope: grip μ(mg + ½ρClA v²), power and drag; fine uniform grid."""
    v = np.arange(0.0, v_max + dv / 2, dv)
    normal = MASS * G + 0.5 * RHO * cla * v**2
    drag = 0.5 * RHO * cda * v**2
    ay = MU * normal / MASS
    ax = (np.minimum(0.5 * MU * normal, power / np.maximum(v, 1.0)) - drag) / MASS
    return Envelope(v=v, ay_max=ay, ax_max=ax, ax_min=(MU * normal + drag) / MASS)


def smooth_curvature(rng, m: int, ds: float) -> np.ndarray:
    """A random periodic curvature: corners of radius ≥ ~40 m joined by straights."""
    s = np.arange(m) * ds
    length = m * ds
    kappa = np.zeros(m)
    for _ in range(8):
        c, w, k = rng.uniform(0, length), rng.uniform(20, 80), rng.uniform(-0.025, 0.025)
        d = (s - c + length / 2) % length - length / 2
        kappa += k * np.exp(-0.5 * (d / w) ** 2)
    return kappa


@pytest.fixture(scope="module")
def env() -> Envelope:
    return downforce_envelope()


def test_circle_is_the_downforce_fixed_point(env):
    radius = 120.0
    prof = speed_profile(np.full(2000, 1.0 / radius), 1.0, env)
    # analytic: v²/R = μ(g + ½ρClA v²/m)  ⇒  v² = μgR / (1 − μ ½ρClA R / m)
    k = MU * 0.5 * RHO * 1.83 / MASS
    v_exact = np.sqrt(MU * G * radius / (1.0 - k * radius))
    assert_allclose(prof.v, v_exact, rtol=1e-5)  # the envelope is tabulated: linear interp error
    # exactly the fixed point of the tabulated envelope (round-off only)
    assert_allclose(prof.v**2 / radius, env.lateral(prof.v), rtol=1e-12)
    assert_allclose(prof.lap_time, 2000.0 / v_exact, rtol=1e-5)
    assert_allclose(prof.ay, prof.v**2 / radius)


def test_lap_time_estimate_on_a_circle_circuit(env):
    circ = circle_circuit(radius=150.0)
    prof = lap_time_estimate(circ, env)
    v = lateral_limit(np.array([1.0 / 150.0]), env)[0]
    assert_allclose(prof.lap_time, 2 * np.pi * 150.0 / v, rtol=1e-4)  # spline length ≈ 2πR
    assert prof.s.shape == circ.s.shape


def test_straight_from_rest_matches_solve_ivp(env):
    ds, m = 1.0, 1501
    prof = speed_profile(np.zeros(m), ds, env, closed=False, v_start=0.0)

    def rhs(_t, y):  # y = (s, v): ds/dt = v, dv/dt = a_x(v), i.e. dv/ds = a_x(v)/v
        return [y[1], env.accel(y[1])]

    hit_end = lambda _t, y: y[0] - (m - 1) * ds  # noqa: E731
    hit_end.terminal = True
    sol = solve_ivp(
        rhs, (0.0, 200.0), [0.0, 0.0], rtol=1e-10, atol=1e-10, dense_output=True, events=hit_end, max_step=0.05
    )
    t_fine = np.linspace(0.0, sol.t[-1], 200_001)
    s_ref, v_ref = sol.sol(t_fine)
    v_at = np.interp(prof.s, s_ref, v_ref)
    # Heun on v² with ds = 1 m is second order (observed ~4e-6); the kink where the power limit
    # P/v takes over from traction and the √ start at v = 0 cost the most
    assert_allclose(prof.v[5:], v_at[5:], rtol=3e-5)
    assert_allclose(prof.lap_time, sol.t[-1], rtol=3e-5)
    print("ERR", np.max(np.abs(prof.v[5:] / v_at[5:] - 1)), prof.lap_time / sol.t[-1] - 1)
    assert prof.v[-1] < env.top_speed


def test_braking_zone_is_constant_decel_parabola():
    a, v0, v_end, ds, m = 12.0, 80.0, 30.0, 0.5, 1201
    v = np.linspace(0.0, 120.0, 241)
    env = Envelope(v=v, ay_max=np.full_like(v, 30.0), ax_max=np.zeros_like(v), ax_min=np.full_like(v, a))
    prof = speed_profile(np.zeros(m), ds, env, closed=False, v_start=v0, v_end=v_end)
    length = (m - 1) * ds
    # v² = v0² − 2·a·(s − s_b) after the brake point s_b, constant v0 before it
    s_b = length - (v0**2 - v_end**2) / (2 * a)
    expect = np.sqrt(np.clip(v0**2 - 2 * a * (prof.s - s_b), v_end**2, v0**2))
    assert_allclose(prof.v, expect, rtol=1e-9, atol=1e-9)  # Heun is exact for constant a
    assert_allclose(prof.ax[prof.s > s_b + 2 * ds][:-1], -a, rtol=1e-9)


def test_closed_lap_is_the_periodic_continuation(rng, env):
    ds, m = 1.0, 3000
    kappa = smooth_curvature(rng, m, ds)
    prof = speed_profile(kappa, ds, env)
    # independent route: an open run over five laps with free ends settles to the periodic one
    unrolled = speed_profile(np.tile(kappa, 5), ds, env, closed=False)
    assert_allclose(prof.v, unrolled.v[2 * m : 3 * m], rtol=1e-12)
    # v[-1] → v[0] is one ordinary step: within the envelope's acceleration and braking
    dv2 = prof.v[0] ** 2 - prof.v[-1] ** 2
    assert -2 * ds * env.ax_min.max() <= dv2 <= 2 * ds * env.ax_max.max()
    assert_allclose(prof.lap_time, unrolled.t[3 * m] - unrolled.t[2 * m], rtol=1e-12)


def test_profile_never_exceeds_lateral_limit(rng, env):
    for scale in (1.0, 0.8):
        e = env.scaled(scale)
        kappa = smooth_curvature(rng, 4000, 1.0) * 3.0
        prof = speed_profile(kappa, 1.0, e)
        assert np.all(prof.v <= lateral_limit(kappa, e) * (1 + 1e-12))
        assert np.all(np.abs(prof.ay) <= e.lateral(prof.v) * (1 + 1e-9))
        assert np.all(prof.v <= e.top_speed + 1e-9)
        assert np.all(np.diff(prof.t) > 0)


def test_reduced_envelope_is_slower(rng, env):
    kappa = smooth_curvature(rng, 2500, 2.0)
    times = [speed_profile(kappa, 2.0, env.scaled(f)).lap_time for f in (0.8, 0.9, 1.0)]
    assert times[0] > times[1] > times[2]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"curvature": np.zeros((3, 3))}, "1-D"),
        ({"curvature": np.array([0.0, np.nan, 0.0])}, "finite"),
        ({"ds": 0.0}, "ds"),
        ({"v_start": 10.0}, "open paths"),
    ],
)
def test_bad_input_is_rejected(env, kwargs, match):
    args = {"curvature": np.zeros(10), "ds": 1.0} | kwargs
    with pytest.raises(ValueError, match=match):
        speed_profile(args.pop("curvature"), args.pop("ds"), env, **args)


def test_kernels_run_without_jit(rng, env, interpreted):
    kappa = smooth_curvature(rng, 600, 2.0)
    code = (
        "import json, sys, numpy as np\n"
        "from promod.lapsim.envelope import Envelope\n"
        "from promod.lapsim.qss import speed_profile\n"
        "d = json.loads(sys.stdin.read())\n"
        "e = Envelope(*(np.array(d[k]) for k in ('v', 'ay', 'ax', 'axn')))\n"
        "p = speed_profile(np.array(d['k']), 2.0, e)\n"
        "print(json.dumps(p.v.tolist()))\n"
    )
    payload = json.dumps(
        {
            "v": env.v.tolist(),
            "ay": env.ay_max.tolist(),
            "ax": env.ax_max.tolist(),
            "axn": env.ax_min.tolist(),
            "k": kappa.tolist(),
        }
    )
    out = interpreted(code, stdin=payload, timeout=120)
    assert_allclose(np.array(json.loads(out)), speed_profile(kappa, 2.0, env).v, rtol=1e-12)
