"""`promod bench`'s FMU figure: the example FMU built on the spot against the native car."""

import pytest

from promod.vehicle import SingleTrack, load_preset
from promod.workflows.bench import fmu_step_overhead


def test_fmu_step_overhead_is_a_ratio_of_two_step_times():
    pytest.importorskip("pythonfmu")
    res = fmu_step_overhead(SingleTrack(load_preset("av21")), steps=20, repeat=1)
    assert set(res) == {"fmu_step_overhead_ratio", "fmu_us_per_step_b1", "native_us_per_step_b1"}
    assert res["fmu_us_per_step_b1"] > 0 and res["native_us_per_step_b1"] > 0
    assert res["fmu_step_overhead_ratio"] == pytest.approx(res["fmu_us_per_step_b1"] / res["native_us_per_step_b1"])
