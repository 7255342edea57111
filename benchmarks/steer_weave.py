"""Steering weave of ProMoD on fast stretches: how much, where, and what an input does to it.

One lap of the shipped (or given) model on a circuit, with the target of the held-out protocol
(Algorithm 1 and the warm-up, as `evaluate_generalized`) or, as a diagnostic, the target fitted
on the reference driver's laps there. Per stretch above --kmh: the steering's 1.8–4 Hz band
(the weave is a ~2.7 Hz limit cycle at 230–290 km/h) as a std [deg], its peak frequency and the
mean target_dv the policy saw (target speed minus the car's, plus any --shift-dv). Two probes
feed the policy a changed input: --shift-dv adds a constant to the speed-demand features
(target_dv, dv@T), --hold replaces named features by a slow moving average of themselves (time
constant ~0.5 s), cutting the oscillation out of them.

    python benchmarks/steer_weave.py --demos /tmp/demos_tumftm --track Monza
    python benchmarks/steer_weave.py --demos /tmp/demos_smooth --track eskerfall --target demonstrated --shift-dv -0.8

Findings (2026-12-17, shipped model): zeroing track_curvature, heading_track or the target
curvatures, holding dist_left/right, or a re-smoothed Monza with constant width all leave the
weave; holding yaw_rate removes it (it is the car-policy loop, not a geometry input). Its
stability hangs on the speed demand: flat out above ~230 km/h the loop is stable where the
target leads the car by more than ~1 m/s (the aims of the training data lead it by 0.75 m/s,
median) and weaves below. On eskerfall (0.34 deg at target_dv +1.08 m/s) --shift-dv -0.8 makes
the same 2.8 Hz weave (8.2 deg, +0.54 m/s); on Monza --shift-dv 1.3 removes it. Algorithm 1's
targets led the car by only 0.2-0.65 m/s on the TUMFTM straights, in part because
`reduced_envelope` scaled the power-limited forward acceleration by the longitudinal share.
Since 2026-12-25 the target's speeds come from `reduced_envelope(flat_out=True)` (the share on
cornering and braking only): the weave's band std, 8 laps, the worst fast stretch of each,
went 11.6 -> 1.0 deg on Hockenheim, 10.2 -> 0.4 on Montreal, 9.6 -> 4.9 on Monza; before,
Algorithm 2's speed scaling removed it only on the straights it scaled. Monza's 5 deg are on the
start straight at 277 km/h (target_dv +0.82 m/s), as with the target fitted on the reference's
own laps there (4.7 deg, +0.88 m/s): what is left is the policy's, at the top speed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.signal import butter, sosfiltfilt

from promod.data import Dataset
from promod.drivers.promod_driver import ProModDriver
from promod.generalize import load_experience
from promod.generalize.warmup import prepare
from promod.model.demonstrations import dataset_circuits, fit_target
from promod.model.ensemble import load_model
from promod.model.library import resolve_model
from promod.sim import simulate_laps
from promod.vehicle import SingleTrack, load_preset

TRACKS = Path(__file__).resolve().parents[2] / "shared" / "tracks" / "tumftm" / "tracks"
SPEED_DEMAND = ("target_dv", "dv@")
HOLD_RATE = 0.02  # per control step: a moving average with a ~0.5 s time constant at 100 Hz
BAND_HZ = (1.8, 4.0)


class ProbedDriver(ProModDriver):
    """ProMoD whose features are shifted or held before the policy sees them; car 0's features,
    as the policy saw them, are logged per step."""

    def __init__(self, *args, shift: dict[int, float], hold: list[int], **kw) -> None:
        self.shift, self.hold, self.log = shift, hold, []
        super().__init__(*args, **kw)

    def reset(self, batch: int, *, rng: np.random.Generator) -> None:
        super().reset(batch, rng=rng)
        inner, held = self._features, {}

        def features(*args):
            x = inner(*args)
            for j, dv in self.shift.items():
                x[:, j] += dv
            for j in self.hold:
                held[j] = x[:, j].copy() if j not in held else held[j] + HOLD_RATE * (x[:, j] - held[j])
                x[:, j] = held[j]
            self.log.append(x[0].copy())
            return x

        self._features = features


def stretches(s: np.ndarray, kmh: np.ndarray, floor: float, min_m: float = 300.0) -> list[tuple[int, int]]:
    """Index ranges [i, j) of the samples above `floor` km/h that cover at least `min_m` of s."""
    fast = np.flatnonzero(kmh > floor)
    if fast.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(fast) > 1)
    out = []
    for a, b in zip(np.r_[fast[0], fast[cuts + 1]], np.r_[fast[cuts], fast[-1]] + 1, strict=True):
        if s[b - 1] - s[a] >= min_m:
            out.append((int(a), int(b)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=Path, required=True)
    ap.add_argument("--track", required=True)
    ap.add_argument("--target", choices=("generalized", "demonstrated"), default="generalized")
    ap.add_argument("--shift-dv", type=float, default=0.0, help="m/s added to target_dv and dv@T")
    ap.add_argument("--hold", default="", help="comma-separated feature names held at their moving average")
    ap.add_argument("--kmh", type=float, default=220.0)
    ap.add_argument("--model", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    dataset = Dataset.open(args.demos)
    csv = TRACKS / f"{args.track}.csv"
    circuit = dataset_circuits(dataset, [args.track], [str(csv)] if csv.is_file() else [])[args.track]
    model = resolve_model(args.model)
    members = load_model(model)
    params = load_preset("av21")
    r_gen, r_warm, r_lap = (np.random.default_rng(s) for s in np.random.SeedSequence(args.seed).spawn(3))
    if args.target == "demonstrated":  # a diagnostic: the reference driver's laps make the target
        laps = dataset.laps(driver=members[0].extra.get("driver"), track=args.track, completed=True)
        target = fit_target(laps, circuit, driver="smooth", track=args.track)
    else:  # the held-out protocol's target (evaluate_generalized)
        known = load_experience(model).without([args.track])
        target = prepare(circuit, known, members, params, rng=r_gen, warmup_rng=r_warm)[2].target
    names = list(members[0].feature_names)
    shift = {j: args.shift_dv for j, n in enumerate(names) if args.shift_dv and n.startswith(SPEED_DEMAND)}
    hold = [names.index(n) for n in args.hold.split(",") if n]
    pm = ProbedDriver(members, target, circuit, shift=shift, hold=hold)
    lap = simulate_laps(SingleTrack(params), pm, circuit, batch=1, laps=1, rng=r_lap).laps[0][0]
    tr = lap.trace
    feats = np.array(pm.log)[-len(tr.s) :]
    steer = np.rad2deg(np.asarray(tr.steer))
    hz = 1.0 / float(np.median(np.diff(tr.t)))
    band = sosfiltfilt(butter(2, BAND_HZ, "bandpass", fs=hz, output="sos"), steer)
    kmh = 3.6 * np.asarray(tr.vx)
    rows = []
    for a, b in stretches(np.asarray(tr.s), kmh, args.kmh):
        x = steer[a:b] - steer[a:b].mean()
        f = np.fft.rfftfreq(x.size, 1.0 / hz)
        peak = f[1 + int(np.argmax(np.abs(np.fft.rfft(x * np.hanning(x.size)))[1:]))]
        rows.append(
            {
                "s_m": [round(float(tr.s[a])), round(float(tr.s[b - 1]))],
                "kmh": round(float(kmh[a:b].mean())),
                "band_std_deg": round(float(band[a:b].std()), 2),
                "peak_hz": round(float(peak), 2),
                "target_dv_ms": round(float(feats[a:b, names.index("target_dv")].mean()), 2),
            }
        )
    out = {"track": args.track, "target": args.target, "shift_dv": args.shift_dv, "hold": hold and args.hold}
    out |= {"completed": bool(lap.completed), "lap_time_s": float(lap.lap_time) if lap.completed else None}
    out["stretches"] = rows
    if args.json:
        print(json.dumps(out, allow_nan=False))
        return
    print(f"{args.track} ({args.target} target, shift_dv {args.shift_dv:+g}, hold {args.hold or '-'}):", end=" ")
    print(f"lap {out['lap_time_s']} s" if lap.completed else "not completed")
    for r in rows:
        print(
            f"  s {r['s_m'][0]:5d}-{r['s_m'][1]:5d} m  {r['kmh']:3d} km/h  weave {r['band_std_deg']:5.2f} deg "
            f"(peak {r['peak_hz']:.2f} Hz)  target_dv {r['target_dv_ms']:+.2f} m/s"
        )


if __name__ == "__main__":
    main()
