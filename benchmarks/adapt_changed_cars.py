"""Feature adaptation from track generalization with changed cars (issue 12's "three changed cars on
three built-in circuits"), each circuit left out of the experience, the changed car's own envelope.

Per car and circuit: the warm-up (`generalize.warmup.prepare`), `adapt` (10 iterations), then 16
laps on the target before and after adaptation; the reference driver with the same car only scores
(10 laps). Prints one JSON line per case and writes them all to --out.

    python benchmarks/adapt_changed_cars.py --out /tmp/cars.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from promod.adapt import AdaptConfig, adapt, start_state, summary
from promod.drivers.promod_driver import ProModDriver
from promod.drivers.reference import ReferenceDriver
from promod.generalize import load_experience
from promod.generalize.warmup import prepare
from promod.model.ensemble import load_model
from promod.model.library import resolve_model
from promod.sim import simulate_laps
from promod.track import builtin
from promod.vehicle import SingleTrack, load_preset


def _median(laps) -> float:
    done = [lap.lap_time for lap in laps if lap.completed]
    return float(np.median(done)) if done else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--presets", default="av21_low_downforce,av21_low_grip,av21_more_power")
    ap.add_argument("--tracks", default="halvorsund,fenwyck,kestrevale")
    ap.add_argument("--iterations", type=int, default=10)
    args = ap.parse_args()
    model = resolve_model(None)
    members, experience = load_model(model), load_experience(model)
    out: dict[str, dict] = {}
    for preset in args.presets.split(","):
        for name in args.tracks.split(","):
            circuit, params = builtin(name), load_preset(preset)
            car = SingleTrack(params)
            _, warm, kept = prepare(
                circuit,
                experience.without([name]),
                members,
                params,
                rng=np.random.default_rng(1),
                warmup_rng=np.random.default_rng(2),
            )
            state = start_state(kept.target)
            adapt(
                state,
                members,
                circuit,
                params,
                iterations=args.iterations,
                rng=np.random.default_rng(3),
                config=AdaptConfig(),
            )
            sm = summary(state, name, 0.0)
            final = state.best if state.best is not None else state.target

            def drive(driver, batch: int, seed: int, circuit=circuit, car=car):
                res = simulate_laps(car, driver, circuit, batch=batch, laps=1, rng=np.random.default_rng(seed))
                return [b[0] for b in res]

            before = drive(ProModDriver(members, kept.target, circuit), 16, 5)
            after = drive(ProModDriver(members, final, circuit), 16, 4)
            ref = drive(ReferenceDriver("smooth", car, circuit), 10, 6)
            ref_median = _median(ref)
            row = {
                "share": warm.fraction,
                "warmup_laps": len(warm.laps),
                "first_complete_iteration": sm["first_complete_iteration"],
                "failed_iterations": [
                    [x["i"], round(x["failure_s_m"] or 0)] for x in sm["iterations"] if not x["completed"]
                ],
                "scaling_gain_s": sm["scaling_gain_s"],
                "before_completed": sum(lap.completed for lap in before),
                "before_ratio": _median(before) / ref_median,
                "final_completed": sum(lap.completed for lap in after),
                "final_ratio": _median(after) / ref_median,
                "reference_completed": sum(lap.completed for lap in ref),
            }
            out[f"{preset}/{name}"] = row
            print(json.dumps({"case": f"{preset}/{name}", **row}), flush=True)
            args.out.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
