"""Shared fixtures: one built-in circuit's mean line (an elastic band takes about a second)."""

import numpy as np
import pytest

from promod.generalize import build_driving_line
from promod.track import builtin, from_centerline


@pytest.fixture(scope="package")
def circuit():
    return builtin("halvorsund")


@pytest.fixture(scope="package")
def mean_line(circuit):
    return build_driving_line(circuit)


@pytest.fixture(scope="package")
def mirrored(circuit):
    """The circuit mirrored in the x axis: every left-hander a right-hander, same s."""
    return from_centerline(
        f"{circuit.name}-mirrored",
        np.asarray(circuit.x),
        -np.asarray(circuit.y),
        np.asarray(circuit.w_left),
        np.asarray(circuit.w_right),
        ds=circuit.ds,
        smoothing=0.0,
    )


@pytest.fixture(scope="package")
def mirrored_line(mirrored):
    return build_driving_line(mirrored)
