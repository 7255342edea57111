"""DAgger data: ProMoD drives, its reference driver labels the states it reaches.

A ProMoD policy trained on its teacher's laps drifts, in the closed loop, into states the teacher
never visited (a steering oscillation, a hairpin entered metres off the line) and fails there.
Without an expert to ask (a team's logs), a stand-in teacher labels them: the baseline
controller on the target's mean line (`drivers.teacher.TargetTeacher`, teacher "baseline").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from promod.data import Dataset
from promod.drivers.blend import BlendedDriver
from promod.drivers.promod_driver import ProModDriver
from promod.drivers.reference import ReferenceDriver
from promod.drivers.teacher import TargetTeacher
from promod.errors import ConfigError, DataError
from promod.model.demonstrations import dataset_track_specs, demonstrated_target
from promod.model.ensemble import load_model
from promod.track import Circuit
from promod.vehicle import SingleTrack, load_preset
from promod.workflows.record_demos import generate_demonstrations

__all__ = ["DAGGER_STINT_LAPS", "TEACHERS", "generate_dagger"]

#: Who labels the states the learner reaches: "reference", the reference driver itself (asked
#: what it would do there), or "baseline", the baseline controller on the track's mean target
#: line at its speeds (no driver asked: what a team with only logs can do).
TEACHERS = ("reference", "baseline")

#: Laps per car: a learner's failure ends its car's run, so short stints lose fewer laps.
DAGGER_STINT_LAPS = 2


def generate_dagger(
    out: Path,
    *,
    model: str | Path,
    demos: str | Path,
    tracks: Sequence[str],
    laps: int,
    expert_share: float = 0.3,
    driver: str | None = None,
    preset: str = "av21",
    seed: int = 0,
    track_files: Sequence[str] = (),
    overwrite: bool = False,
    progress: Callable[[str, float], None] | None = None,
    teacher: str = "reference",
) -> dict[str, Any]:
    """Record `laps` laps per track driven by `model` with `expert_share` of the reference
    driver's inputs, labelled with the reference driver's commands, as a dataset at `out`.

    `demos` holds the reference driver's demonstrations: they give each track's target
    trajectory, the lines ProMoD samples, as in `promod evaluate`. Returns what
    `generate_demonstrations` returns.

    The trained model drives each track with a share of the reference driver's inputs blended in
    (`drivers.blend.BlendedDriver`), and the reference driver's own commands in those states are
    recorded as the labels: a dataset in the demonstrations' format, which a next training adds to
    the demonstrations (`promod train --demos DEMOS --demos DAGGER`).

    `teacher` "baseline" puts `drivers.teacher.TargetTeacher` in the reference driver's place,
    as the expert blended in and the labeller: the reference driver is never asked.
    """
    if not 0.0 <= expert_share <= 1.0:
        raise ConfigError(f"--expert-share must lie in [0, 1], got {expert_share}")
    if teacher not in TEACHERS:
        raise ConfigError(f"--teacher {teacher!r} is unknown; use one of {', '.join(TEACHERS)}")
    members = load_model(model)
    driver = driver or members[0].extra.get("driver")
    dataset = Dataset.open(demos)
    if driver not in dataset.drivers:
        raise DataError(f"{dataset.path}: no laps of driver {driver!r}; drivers: {', '.join(dataset.drivers)}")
    specs = dataset_track_specs(dataset, tracks, track_files)

    car = SingleTrack(load_preset(preset)) if teacher == "baseline" else None

    def learner_at_wheel(ref: ReferenceDriver, circuit: Circuit) -> BlendedDriver:
        _, target = demonstrated_target(dataset, driver, circuit)
        expert = ref
        if teacher == "baseline":
            expert = TargetTeacher(car, circuit, target.mean_lines())
            expert.record_aims = True
        return BlendedDriver(expert, ProModDriver(members, target, circuit), expert_share)

    dagger = {
        "model": str(Path(model).resolve()),
        "demos": str(Path(demos).resolve()),
        "expert_share": expert_share,
        "teacher": teacher,
    }
    return generate_demonstrations(
        out,
        drivers=[driver],
        tracks=[specs[t] for t in tracks],
        laps=laps,
        preset=preset,
        seed=seed,
        overwrite=overwrite,
        executor=learner_at_wheel,
        stint_laps=DAGGER_STINT_LAPS,
        manifest_extra={"dagger": dagger},
        progress=progress,
    )
