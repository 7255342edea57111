"""From demonstration laps to what ProMoD learns: target trajectories and training sequences.

Per track, a driver's completed laps give its global target trajectory (`fit_target`); each lap
becomes features relative to the line the driver had in mind on it (the reference driver's
recorded aim, else its own reconstruction or the track's mean line), labelled with its actions.
In the closed loop a sampled line takes that place: the network learns to follow a line.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from promod.data import Dataset
from promod.data.records import LapData
from promod.errors import ConfigError, DataError, ModelError
from promod.model.features import (
    DEFAULT_PREVIEW_TIMES,
    car_state_from_lap,
    compute_features,
    feature_names,
)
from promod.model.target_lines import TargetLines
from promod.model.target_trajectory import TargetTrajectory
from promod.track import Circuit, builtin_names, load_track

__all__ = [
    "AIMLESS_LINES",
    "TrackDemos",
    "aim_line",
    "dataset_circuits",
    "dataset_track_specs",
    "demonstrated_target",
    "fit_target",
    "input_columns",
    "lap_sequence",
    "policy_inputs",
    "track_demos",
]

#: Features the policy does not read by default: the previous actions. With them a network fits
#: the demonstrations by copying its last command (a_t ≈ a_t−1, the "copycat" shortcut) and
#: never learns to answer the car's state; in the closed loop its first wrong command persists
#: and the car leaves the track within a second. The recurrent state carries its memory instead.
NOT_INPUTS = ("prev_steer", "prev_throttle", "prev_brake")


#: What a completed lap without recorded aims is learnt against (`track_demos`): "own", its own
#: ProMP reconstruction, or "mean", the track's mean target line. Measured on the reference
#: driver's laps with their aims dropped (bundles/README.md): 0 % of laps completed with "own",
#: 24 % with "mean" (12 training circuits, 8 laps each, no DAgger).
AIMLESS_LINES = ("own", "mean")

#: Seconds cut from the end of a failed lap: there the car is already lost (sliding off, spinning)
#: and what the driver commands cannot save it.
FAILED_TAIL_S = 1.0
#: Shortest sequence [samples] worth keeping from a failed lap (a couple of seconds).
MIN_SEQUENCE = 200


def policy_inputs(preview_times: Sequence[float] = DEFAULT_PREVIEW_TIMES) -> tuple[str, ...]:
    """Names of the features the policy reads by default (all but `NOT_INPUTS`)."""
    return tuple(n for n in feature_names(tuple(preview_times)) if n not in NOT_INPUTS)


def input_columns(inputs: Sequence[str], preview_times: Sequence[float]) -> np.ndarray:
    """Column indices of `inputs` in `compute_features`' output for these preview times."""
    names = feature_names(tuple(preview_times))
    unknown = [n for n in inputs if n not in names]
    if unknown:
        raise ModelError(f"unknown policy input {unknown[0]!r}; features: {', '.join(names)}")
    return np.array([names.index(n) for n in inputs], dtype=np.int64)


def dataset_track_specs(dataset: Dataset, tracks: Sequence[str], track_files: Sequence[str] = ()) -> dict[str, str]:
    """Where each track's circuit comes from: its built-in name, a CSV the dataset's manifest
    names (`track_specs`, written by `promod demos generate`), or one of `track_files` whose
    stem is the track."""
    specs = dict(dataset.manifest.get("track_specs", {}))
    for f in track_files:
        specs[Path(f).stem] = str(f)
    out = {}
    for track in tracks:
        spec = track if track in builtin_names() else specs.get(track)
        if spec is None or (spec != track and not Path(spec).is_file()):
            raise DataError(
                f"{dataset.path}: track {track!r} is not built in and no CSV of it is known; "
                "pass its file with --track-file"
            )
        out[track] = spec
    return out


def dataset_circuits(dataset: Dataset, tracks: Sequence[str], track_files: Sequence[str] = ()) -> dict[str, Circuit]:
    """The circuit of each track (`dataset_track_specs`)."""
    return {t: load_track(spec) for t, spec in dataset_track_specs(dataset, tracks, track_files).items()}


def demonstrated_target(dataset: Dataset, driver: str, circuit: Circuit) -> tuple[list[LapData], TargetTrajectory]:
    """The driver's completed laps on `circuit` (its name is the track's) and the target
    trajectory fitted on them: the lines ProMoD samples there (`promod evaluate`, DAgger)."""
    laps = dataset.laps(driver=driver, track=circuit.name, completed=True)
    if len(laps) < 2:
        raise DataError(f"{dataset.path}: {driver!r} needs at least 2 completed laps on {circuit.name!r}")
    return laps, fit_target(laps, circuit, driver=driver, track=circuit.name)


def fit_target(
    laps: Sequence[LapData], circuit: Circuit, *, driver: str, track: str, spacing: float | None = None
) -> TargetTrajectory:
    """The target trajectory of a driver's completed `laps`: fitted on the lines they aimed at
    when every lap recorded its aim (a reference driver), else on the paths driven (a log).

    The policy learns against the aim, and a car runs a little off its aim in the same way every
    lap (1 m inside it at halvorsund's hairpin apex, 0.5 m/s slower on average). A target fitted
    on the driven paths would carry that offset, and the policy would add it once more: 1 m past
    the apex is off the track.
    """
    done = [lap for lap in laps if lap.completed]
    kw = {} if spacing is None else {"spacing": spacing}
    if len(done) >= 2:
        s = TargetTrajectory.grid(float(circuit.length))
        aims = [aim_line(lap, circuit, s) for lap in done]
        if all(a is not None for a in aims):
            lines = TargetLines(
                s, float(circuit.length), *(np.concatenate([getattr(a, k) for a in aims]) for k in "xyv")
            )
            return TargetTrajectory.fit_lines(lines, circuit, driver=driver, track=track, **kw)
    return TargetTrajectory.fit(done, circuit, driver=driver, track=track, **kw)


@dataclass(frozen=True, eq=False)
class TrackDemos:
    """One driver's demonstrations on one track, ready for training.

    Attributes
    ----------
    track : str
    target : TargetTrajectory
        The ProMP fitted on the track's completed laps.
    sequences : list of (lap_id, features (T, F) float32, actions (T, 3) float32)
        One entry per completed lap; actions: steering-wheel angle [rad], throttle, brake.
    """

    track: str
    target: TargetTrajectory
    sequences: list[tuple[str, np.ndarray, np.ndarray]]


def aim_line(lap: LapData, circuit: Circuit, s_grid: np.ndarray, fill: TargetLines | None = None) -> TargetLines | None:
    """The line and speed the driver aimed at on this lap (batch 1, on `s_grid`), from the
    lap's aim columns; None when the lap has none (an imported log).

    A reference driver's car is always a little off its aim (delay, lag, motor noise), and its
    commands correct that: against the aim the labels hold those corrections, against the lap's
    own path (its reconstruction) the offsets are ~0 and the network never learns to correct.
    A failed lap aimed only as far as it got: past that, the line is `fill` (batch 1 on
    `s_grid`, e.g. the track's mean line), so that previews near the end look at a real line.
    """
    ax, ay, av = (np.asarray(getattr(lap, k), dtype=float) for k in ("aim_x", "aim_y", "aim_v"))
    ok = np.isfinite(ax) & np.isfinite(ay) & np.isfinite(av) & (av > 0.0)
    if ok.sum() < 0.9 * ax.size or ok.sum() < 8:
        return None
    s, n = circuit.to_frenet(ax[ok], ay[ok])
    order = np.argsort(s)
    s, n, v = s[order], n[order], av[ok][order]
    n_g = np.interp(s_grid, s, n, period=circuit.length)
    v_g = np.interp(s_grid, s, v, period=circuit.length)
    x, y, _ = circuit.to_cartesian(s_grid, n_g)
    if fill is not None and not lap.completed:
        lap_s = np.asarray(lap.s, dtype=float)
        reached = (lap_s[ok][-1] - lap_s[0]) % circuit.length  # the car got no further than its last sample
        rest = np.mod(np.asarray(s_grid) - lap_s[0], circuit.length) > reached
        x, y, v_g = np.where(rest, fill.x[0], x), np.where(rest, fill.y[0], y), np.where(rest, fill.v[0], v_g)
    return TargetLines(np.asarray(s_grid, dtype=float), float(circuit.length), x[None], y[None], v_g[None])


def lap_sequence(lap: LapData, target_line, circuit: Circuit) -> tuple[np.ndarray, np.ndarray]:
    """Features (T, F) and actions (T, 3) of a recorded lap against a target line (batch 1)."""
    feats = compute_features(car_state_from_lap(lap), target_line, circuit, dtype=np.float32)
    actions = np.stack([lap.steer, lap.throttle, lap.brake], axis=1).astype(np.float32)
    return feats, actions


def track_demos(
    dataset: Dataset,
    driver: str,
    circuits: Mapping[str, Circuit],
    *,
    tracks: Sequence[str] | None = None,
    spacing: float | None = None,
    targets: Mapping[str, TargetTrajectory] | None = None,
    aimless_line: str = "own",
) -> list[TrackDemos]:
    """Target trajectories and training sequences of `driver` on each of `tracks`.

    Completed laps, and failed laps that recorded where the driver aimed (DAgger data, see
    `workflows.dagger`) up to FAILED_TAIL_S before the failure.

    Parameters
    ----------
    dataset : Dataset
    driver : str
    circuits : mapping of track name to Circuit
        The circuit of every track used (the dataset stores laps, not circuits).
    tracks : track names, default all of the driver's tracks in the dataset.
    spacing : float, m, optional
        ProMP basis spacing (default `target_trajectory.DEFAULT_SPACING`).
    targets : mapping of track name to TargetTrajectory, optional
        Target trajectories to use instead of fitting them on this dataset's laps (those of the
        demonstrations, when this dataset holds DAgger laps).
    aimless_line : "own" or "mean"
        The line a completed lap without aims (a log) is learnt against: its own ProMP
        reconstruction, or the track's mean target line. Against its own path a lap's offsets are
        ~0 and the labels never show a correction; against the mean line they hold the lap's
        deviations from the usual line and what the driver did about them (`AIMLESS_LINES`).
    """
    if aimless_line not in AIMLESS_LINES:
        raise ConfigError(f"aimless line {aimless_line!r} is unknown; use one of {', '.join(AIMLESS_LINES)}")
    if driver not in dataset.drivers:
        raise DataError(f"{dataset.path}: no laps of driver {driver!r}; drivers: {', '.join(dataset.drivers)}")
    names = list(tracks) if tracks is not None else dataset.tracks
    out = []
    for track in names:
        if track not in circuits:
            raise DataError(f"{dataset.path}: no circuit for track {track!r}")
        laps = dataset.laps(driver=driver, track=track)
        done = [lap for lap in laps if lap.completed]
        circuit = circuits[track]
        if targets is not None and track in targets:
            target = targets[track]
        elif done:
            target = fit_target(done, circuit, driver=driver, track=track, spacing=spacing)
        else:
            raise DataError(f"{dataset.path}: driver {driver!r} has no completed lap on {track!r}")
        own = target.reconstruct(done) if done else None
        mean = target.mean_lines()
        seqs, k_done = [], -1
        for lap in laps:
            k_done += lap.completed
            line = aim_line(lap, circuit, target.s, fill=mean)
            if line is None and not lap.completed:
                continue  # a failed lap without aims: no line to learn against
            if line is None:
                line = mean if aimless_line == "mean" else own.take(k_done)
            f, a = lap_sequence(lap, line, circuit)
            if not lap.completed:
                t = np.asarray(lap.t, dtype=float)
                keep = t <= t[-1] - FAILED_TAIL_S
                if keep.sum() < MIN_SEQUENCE:
                    continue
                f, a = f[keep], a[keep]
            seqs.append((f"{track}/{lap.session}/{lap.lap}", f, a))
        out.append(TrackDemos(track, target, seqs))
    return out
