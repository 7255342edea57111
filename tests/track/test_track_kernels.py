"""The compiled kernels: twins under NUMBA_DISABLE_JIT=1, the crossing sweep against brute force."""

import json
import os
import subprocess
import sys

import numpy as np
from track_helpers import brute_force_crossings

from promod.track import builtin
from promod.track.geometry import polyline_crossings

TWIN = r"""
import json, numpy as np
from promod.track import circle_circuit, from_centerline
from promod.track.geometry import polyline_crossings
c = circle_circuit(radius=60.0, width=10.0)
rng = np.random.default_rng(5)
s, n = rng.uniform(0, c.length, 50), rng.uniform(-5, 5, 50)
x, y, psi = c.to_cartesian(s, n)
s2, n2 = c.to_frenet(x, y)
px, py, _ = c.to_cartesian(np.linspace(-20.0, 60.0, 200), 3.0)  # a path across s = 0
sp, np_ = c.to_frenet(px, py)
sh, nh = c.to_frenet(x, y, s_hint=s + 50.0)  # hints beyond the window: its nearest point
t = np.linspace(0, 4 * np.pi, 300, endpoint=False)
r = 100 + 20 * np.sin(1.5 * t)
pairs = polyline_crossings(np.column_stack([r * np.cos(t), r * np.sin(t)]))
print(json.dumps({"x": x.tolist(), "s2": s2.tolist(), "n2": n2.tolist(), "sp": sp.tolist(),
                  "np": np_.tolist(), "sh": sh.tolist(), "nh": nh.tolist(),
                  "w": c.w_left.tolist(), "pairs": sorted(map(sorted, pairs.tolist()))}))
"""


def _run(env_extra):
    env = {**os.environ, **env_extra}
    out = subprocess.run([sys.executable, "-c", TWIN], env=env, capture_output=True, text=True, check=True, timeout=120)
    return json.loads(out.stdout)


def test_kernels_run_without_jit():
    jit, plain = _run({}), _run({"NUMBA_DISABLE_JIT": "1"})
    for key in ("x", "s2", "n2", "sp", "np", "sh", "nh", "w"):
        np.testing.assert_allclose(plain[key], jit[key], rtol=0, atol=1e-9)
    assert plain["pairs"] == jit["pairs"] and len(jit["pairs"]) == 3


def test_crossing_sweep_matches_brute_force(rng):
    for _ in range(5):  # random closed polylines: many crossings
        pts = rng.uniform(-100.0, 100.0, size=(60, 2))
        assert polyline_crossings(pts).shape[0] == brute_force_crossings(pts)
        other = rng.uniform(-100.0, 100.0, size=(40, 2))
        assert polyline_crossings(pts, other).shape[0] == brute_force_crossings(pts, other)
    c = builtin("fenwyck")  # a simple one: none
    left = c.left_boundary[::3]
    assert polyline_crossings(left).shape == (0, 2) and brute_force_crossings(left) == 0
