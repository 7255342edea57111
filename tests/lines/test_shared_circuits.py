"""Lines on the 23 real TUMFTM circuits against TUMFTM's own minimum-curvature racelines.

RMS lateral distance: the reference raceline's points are projected onto the circuit (n_ref at
s_ref) and our line's n is interpolated at those s. Skips without ../shared.
"""

import warnings

import numpy as np
import pytest

from promod.lines import curvature_energy, elastic_band, min_curvature_line
from promod.track import from_centerline

MARGIN = 0.75  # the default: the clearance TUMFTM's racelines keep (see min_curvature_line)

# the 23 real circuits, both line methods: ~25 s, run with -m slow
pytestmark = pytest.mark.slow


def _rms(circuit, line, s_ref, n_ref):
    return float(np.sqrt(np.mean((circuit.interp(line.n, s_ref) - n_ref) ** 2)))


@pytest.fixture(scope="module")
def results(shared_tracks):
    out = {}
    for path in shared_tracks:
        d = np.loadtxt(path, delimiter=",")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a TrackWarning where the data narrows a hairpin
            circuit = from_centerline(path.stem, *d.T)
        ref = np.loadtxt(path.parent.parent / "racelines" / path.name, delimiter=",")
        s_ref, n_ref = circuit.to_frenet(ref[:, 0], ref[:, 1])
        lines = {
            "exact": min_curvature_line(circuit, linearisation="exact"),
            "tum": min_curvature_line(circuit, linearisation="tum"),
            "elastic": elastic_band(circuit),
            "contraction": elastic_band(circuit, bending=0.0),
        }
        out[path.stem] = {
            key: {
                "rms": _rms(circuit, line, s_ref, n_ref),
                "energy": curvature_energy(line, circuit),
                "clearance": float(line.clearance(circuit).min()),
            }
            for key, line in lines.items()
        }
    return out


def _failures(results, test):
    return {name: msg for name, r in results.items() if (msg := test(r))}


def test_tum_linearisation_reproduces_tumftm_racelines(results):
    bad = _failures(results, lambda r: r["tum"]["rms"] > 1.5 and f"{r['tum']['rms']:.2f} m")
    assert not bad, f"RMS to TUMFTM's raceline above 1.5 m: {bad}"


def test_exact_min_curvature_is_near_tumftm_and_lower(results):
    bad = _failures(results, lambda r: r["exact"]["rms"] > 3.0 and f"{r['exact']['rms']:.2f} m")
    assert not bad, f"RMS to TUMFTM's raceline above 3 m: {bad}"
    # the exact linearisation finds a lower ∫κ² ds than TUM's on every circuit
    worse = _failures(
        results,
        lambda r: (
            r["exact"]["energy"] > r["tum"]["energy"] * (1 + 1e-4)
            and f"{r['exact']['energy']:.4f} > {r['tum']['energy']:.4f}"
        ),
    )
    assert not worse, worse


def test_elastic_band_is_near_the_racing_line(results):
    bad = _failures(results, lambda r: r["elastic"]["rms"] > 3.0 and f"{r['elastic']['rms']:.2f} m")
    assert not bad, f"RMS to TUMFTM's raceline above 3 m: {bad}"
    ratio = {n: r["elastic"]["energy"] / r["exact"]["energy"] for n, r in results.items()}
    assert max(ratio.values()) < 1.5, ratio
    contraction = {n: r["contraction"]["energy"] / r["exact"]["energy"] for n, r in results.items()}
    assert all(contraction[n] > ratio[n] for n in results), contraction
    assert 1.5 < np.median(list(contraction.values())) < 4.0, contraction  # DESIGN: 2-3x


def test_every_line_keeps_the_margin(results):
    bad = {
        (name, key): f"{v['clearance']:.4f} m"
        for name, r in results.items()
        for key, v in r.items()
        if v["clearance"] < MARGIN - 1e-9
    }
    assert not bad, f"clearance below the {MARGIN} m margin: {bad}"
