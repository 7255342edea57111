"""Track generalization on the 23 TUMFTM circuits as unseen tracks (issue 11's "Targets").

The shipped default model (policy and experience from the 12 built-in training circuits) on each
circuit: Algorithm 1's target, the warm-up, then 16 flying laps; the reference driver's laps on
the circuit only score (`promod.evaluate.generalized`). Also, as a yardstick of the corridor
metric itself, the share of the reference laps' points inside the 2σ corridor of a target
fitted on those very laps (never driven).

    promod demos generate --drivers smooth --tracks $(ls ../shared/tracks/tumftm/tracks/*.csv | paste -sd,) \\
        --laps 10 --out /tmp/demos_tumftm
    python benchmarks/generalize_sweep.py --demos /tmp/demos_tumftm --out /tmp/sweep [--report]

The built-in circuits the same way (each left out of the experience, not of the policy's training):

    promod demos generate --drivers smooth --tracks $BUILTIN --laps 10 --seed 3 --out /tmp/demos_known
    python benchmarks/generalize_sweep.py --demos /tmp/demos_known --tracks $BUILTIN --out /tmp/sweep_known

Writes OUT/sweep.json (per circuit, the keys of `evaluate_generalized` plus
`demonstrated_corridor_pct`) and OUT/table.md, one line per circuit as it finishes.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from promod.data import Dataset
from promod.evaluate.generalized import evaluate_generalized
from promod.model.demonstrations import dataset_circuits, fit_target
from promod.model.library import resolve_model

TRACKS = Path(__file__).resolve().parents[2] / "shared" / "tracks" / "tumftm" / "tracks"


def _demonstrated_corridor(dataset: Dataset, track: str, files: list[str]) -> float:
    """Share [%] of the reference laps' points inside the 2σ corridor of the target fitted on them."""
    circuit = dataset_circuits(dataset, [track], files)[track]
    laps = dataset.laps(driver="smooth", track=track, completed=True)
    target = fit_target(laps, circuit, driver="smooth", track=track)
    _, lo, hi = target.corridor(circuit, 2.0)
    inside = total = 0
    for lap in laps:
        s, n = np.asarray(lap.s), np.asarray(lap.n)
        inside += int(
            np.sum(
                (n >= np.interp(s, target.s, lo, period=circuit.length))
                & (n <= np.interp(s, target.s, hi, period=circuit.length))
            )
        )
        total += s.size
    return 100.0 * inside / total


def _fmt(x, spec: str) -> str:
    return "–" if x is None else format(x, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--laps", type=int, default=16)
    ap.add_argument("--tracks", default="", help="comma-separated subset (default: all 23)")
    ap.add_argument("--report", action="store_true", help="also OUT/report/ (figures per circuit)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=None, help="model directory or shipped name (default: the shipped default)")
    args = ap.parse_args()
    csvs = sorted(TRACKS.glob("*.csv"))
    names = [t for t in args.tracks.split(",") if t] or [c.stem for c in csvs]
    dataset = Dataset.open(args.demos)
    model = resolve_model(args.model)
    args.out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict] = {}
    table = args.out / "table.md"
    table.write_text(
        "| circuit | completed % | lap-time ratio | corridor % (demonstrated) | predicted spread ratio "
        "| driven spread ratio | warm-up laps | share | generalize s |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    t0 = time.perf_counter()
    for track in names:
        csv = TRACKS / f"{track}.csv"
        files = [str(csv)] if csv.is_file() else []  # else a built-in circuit, left out of the experience
        res = evaluate_generalized(
            model,
            args.demos,
            tracks=[track],
            laps=args.laps,
            seed=args.seed,
            track_files=files,
            report=args.out / "report" / track if args.report else None,
        )[track]
        res["demonstrated_corridor_pct"] = _demonstrated_corridor(dataset, track, files)
        rows[track] = res
        (args.out / "sweep.json").write_text(json.dumps(rows, indent=2, allow_nan=False))
        ratio = res["lap_time_ratio"]
        with table.open("a") as fh:
            fh.write(
                f"| {track} | {res['completed_pct']:.1f} | {_fmt(ratio, '.4f')} | "
                f"{_fmt(res['corridor_coverage_pct'], '.1f')} ({res['demonstrated_corridor_pct']:.1f}) | "
                f"{_fmt(res['predicted_spread_ratio'], '.2f')} | {_fmt(res['line_std_ratio'], '.2f')} | "
                f"{res['warmup_laps']} | {res['envelope_fraction']:.3f} | {res['generalize_s']:.1f} |\n"
            )
        print(
            f"{track}: {res['completed_pct']:.1f} % ratio {_fmt(ratio, '.4f')} ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
