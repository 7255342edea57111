"""Covariance taper: PSD by construction, diagonal kept, the hard band is not PSD."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from promod.errors import ModelError
from promod.promp import (
    TAPER_KINDS,
    Basis,
    centre_distance,
    factor_matrix,
    mask_covariance,
)


def random_psd(rng, d, rank=None):
    a = rng.standard_normal((d, rank or d))
    return a @ a.T


def min_eig_ok(m):
    lam = np.linalg.eigvalsh(m)
    return lam.min() >= -1e-10 * np.abs(lam).max()


@pytest.mark.parametrize("kind", TAPER_KINDS)
@pytest.mark.parametrize("periodic", [True, False])
@pytest.mark.parametrize("bandwidth", [15.0, 60.0, 150.0, 400.0])
def test_factor_matrix_is_psd_with_unit_diagonal(kind, periodic, bandwidth):
    b = Basis(600.0, 40, periodic=periodic)
    f = factor_matrix(b, bandwidth, kind)
    assert f.shape == (40, 40)
    assert_allclose(np.diag(f), 1.0)
    assert_allclose(f, f.T)
    assert min_eig_ok(f)
    assert np.all(f <= 1.0 + 1e-12)


def test_compact_taper_is_zero_beyond_bandwidth():
    b = Basis(900.0, 30)
    d = centre_distance(b)
    for kind in ("wendland", "gaspari_cohn"):
        f = factor_matrix(b, 120.0, kind)
        assert np.all(f[d >= 120.0] == 0.0)
        assert np.all(f[d < 119.0] > 0.0)


def test_chordal_distance():
    b = Basis(100.0, 4)  # centres 0, 25, 50, 75
    d = centre_distance(b)
    assert_allclose(d[0], [0.0, 100 / np.pi * np.sin(np.pi / 4), 100 / np.pi, 100 / np.pi * np.sin(np.pi / 4)])


@pytest.mark.parametrize("kind", TAPER_KINDS)
def test_masking_keeps_psd_and_diagonal(rng, kind):
    b = Basis(500.0, 25)
    f = factor_matrix(b, 80.0, kind)
    for rank in (3, 20, 75):  # rank-deficient (few laps) and full
        cov = random_psd(rng, 75, rank)
        out = mask_covariance(cov, f, 3)
        assert min_eig_ok(out)
        assert_allclose(np.diag(out), np.diag(cov), rtol=1e-15)
        # every 25×25 block is the Schur product with F
        assert_allclose(out[25:50, 50:75], cov[25:50, 50:75] * f)


def test_hard_band_is_not_psd_but_taper_is(rng):
    """Why the paper's F_k must be a taper: a 0/1 band breaks PSD; the Schur product does not."""
    b = Basis(600.0, 40, periodic=False)
    d = centre_distance(b)
    band = (d <= 2.5 * b.spacing).astype(float)  # ones within 2 neighbours, zero beyond
    assert np.linalg.eigvalsh(band).min() < -0.1  # the band itself is indefinite
    # a fully correlated (rank 1, PSD) covariance masked by the band is indefinite too
    v = np.ones(40)
    assert np.linalg.eigvalsh(np.outer(v, v) * band).min() < -0.1
    taper = factor_matrix(b, 2.5 * b.spacing)
    assert min_eig_ok(np.outer(v, v) * taper)


def test_geodesic_distance_can_break_psd():
    """Periodic basis: the Gaussian of the wrapped (geodesic) distance is not PSD on a circle
    for a wide bandwidth; of the chordal distance it is (the circle embedded in the plane)."""
    b = Basis(100.0, 50)
    c = b.centres
    geo = np.abs((c[:, None] - c[None, :] + 50.0) % 100.0 - 50.0)
    k = 30.0
    assert np.linalg.eigvalsh(np.exp(-(geo**2) / (2 * k**2))).min() < -1e-6
    assert min_eig_ok(factor_matrix(b, k, "gaussian"))


def test_bad_inputs_raise():
    b = Basis(100.0, 10)
    with pytest.raises(ModelError, match="unknown kind"):
        factor_matrix(b, 10.0, "box")
    with pytest.raises(ModelError, match="bandwidth"):
        factor_matrix(b, 0.0)
    with pytest.raises(ModelError, match="shape"):
        mask_covariance(np.eye(20), np.eye(10), 3)
