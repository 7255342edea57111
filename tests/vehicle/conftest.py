"""Fixtures for the vehicle tests: presets and models built once per session."""

import pytest

from promod.vehicle import SingleTrack, load_preset


@pytest.fixture(scope="session")
def av21():
    return load_preset("av21")


@pytest.fixture(scope="session")
def av21_model(av21) -> SingleTrack:
    return SingleTrack(av21)


@pytest.fixture(scope="session")
def lmp_model() -> SingleTrack:
    return SingleTrack(load_preset("lmp_like"))
