"""Gaussian RBF basis: Eq. (1) values, periodic wrap without a seam, block layout of Ψ."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from promod.errors import ModelError
from promod.promp import Basis


def test_open_basis_is_eq1():
    b = Basis(100.0, 11, width=7.0, periodic=False)
    assert_allclose(b.centres, np.linspace(0.0, 100.0, 11))
    s = np.array([0.0, 3.3, 57.0, 100.0])
    expect = np.exp(-((s[:, None] - b.centres[None]) ** 2) / (2 * 7.0**2))  # h = width²
    assert_allclose(b.at(s), expect, rtol=1e-14)


def test_periodic_basis_has_no_seam():
    b = Basis(628.0, 21)
    assert b.width == pytest.approx(628.0 / 21)  # default width = spacing
    assert_allclose(b.at(0.0), b.at(628.0), rtol=0, atol=1e-15)
    assert_allclose(b.at(-5.0), b.at(623.0), rtol=1e-12, atol=1e-15)
    # smooth across s = 0: a one-sided difference quotient matches on both sides
    eps = 1e-4
    left = (b.at(0.0) - b.at(-eps)) / eps
    right = (b.at(eps) - b.at(0.0)) / eps
    assert_allclose(left, right, atol=1e-5)


def test_periodic_basis_is_shift_equivariant():
    """Shifting s by one spacing moves every RBF to its neighbour (no special first/last one)."""
    b = Basis(400.0, 16)
    s = np.linspace(0.0, 400.0, 97)
    assert_allclose(b.at(s + b.spacing), np.roll(b.at(s), 1, axis=1), atol=1e-13)


@settings(max_examples=40, deadline=None)
@given(st.floats(-1e4, 1e4, allow_nan=False), st.integers(-3, 3))
def test_periodic_wrap_hypothesis(s, k):
    b = Basis(300.0, 10)
    assert_allclose(b.at(s), b.at(s + k * 300.0), atol=1e-9)


def test_block_is_variable_major_block_diagonal():
    b = Basis(200.0, 8)
    s = np.linspace(0.0, 190.0, 20)
    psi = b.block(s, 3)
    phi = b.at(s)
    assert psi.shape == (60, 24)
    for i in range(3):
        for j in range(3):
            blk = psi[i * 20 : (i + 1) * 20, j * 8 : (j + 1) * 8]
            assert_allclose(blk, phi if i == j else 0.0)


def test_with_spacing_rounds_count():
    b = Basis.with_spacing(3095.2, 30.0)
    assert b.n_basis == 103 and b.periodic
    assert abs(b.spacing - 30.0) < 0.2
    o = Basis.with_spacing(100.0, 10.0, periodic=False)
    assert o.n_basis == 11 and o.spacing == pytest.approx(10.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"length": -1.0, "n_basis": 10}, "length"),
        ({"length": 100.0, "n_basis": 2}, "n_basis"),
        ({"length": 100.0, "n_basis": 10, "width": 0.0}, "width"),
    ],
)
def test_bad_basis_raises(kwargs, match):
    with pytest.raises(ModelError, match=match):
        Basis(**kwargs)


def test_bad_s_raises():
    b = Basis(100.0, 10)
    with pytest.raises(ModelError, match="non-finite"):
        b.at([1.0, np.nan])
    with pytest.raises(ModelError, match="1-D"):
        b.at(np.zeros((2, 2)))


@pytest.mark.parametrize(("length", "n_basis", "width"), [(4978.0, 415, None), (120.0, 12, None), (50.0, 4, 30.0)])
def test_fast_offsets_and_basis_are_the_plain_formulas_bit_for_bit(length, n_basis, width):
    """offsets without the float modulo, Φ without the exps that underflow: the same bits."""
    b = Basis(length, n_basis, width)
    rng = np.random.default_rng(0)
    c, h = b.centres, b.width**2
    for s in (
        np.linspace(0.0, length, 1001),
        rng.uniform(-3 * length, 3 * length, 2000),
        c + 0.5 * length,  # offsets of exactly ±L/2, where the modulo rounds to L
        np.nextafter(c + 0.5 * length, 0.0),
        np.array([0.0, -0.0, length]),
    ):
        d = np.mod(s, length)[:, None] - c[None, :]
        d = (d + 0.5 * length) % length - 0.5 * length
        phi = sum(np.exp(-((d + k * length) ** 2) / (2.0 * h)) for k in (0.0, -1.0, 1.0))
        assert np.array_equal(b.offsets(s), d)
        assert np.array_equal(b.at(s), phi)
