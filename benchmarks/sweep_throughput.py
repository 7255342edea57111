"""Sweep throughput on the local pool and on a local Ray cluster, 1 and 2 workers (JSON on stdout).

    python benchmarks/sweep_throughput.py --setups 4 --laps 2 --repeat 3

The same figures as `promod bench --json` (sweep_laps_per_s_pool, sweep_laps_per_s_ray, the
speed-ups), with the sizes as options. Starts and ends its own Ray cluster on 127.0.0.1. On a
shared machine the pool and Ray take turns `--repeat` times; `median` is over every round and
`median_quiet` over the rounds in which other processes used under `--quiet-cores` cores.
"""

import argparse
import json
import statistics


def _medians(rounds: list[dict]) -> dict | None:
    if not rounds:
        return None
    keys = rounds[0]["laps_per_s"]
    return {
        "rounds": len(rounds),
        "laps_per_s": {k: statistics.median(r["laps_per_s"][k] for r in rounds) for k in keys},
        "speedup": statistics.median(r["speedup"] for r in rounds),
    }


def _quiet(res: dict, limit: float) -> bool:
    loads = res["other_load_cores"].values()
    return all(v is not None and v < limit for v in loads)


def main() -> None:
    from promod.sweep.throughput import local_ray_cluster, sweep_throughput

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setups", type=int, default=4)
    ap.add_argument("--laps", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1, help="rounds of pool then Ray")
    ap.add_argument("--quiet-cores", type=float, default=0.25, help="most cores others may use in a quiet round")
    ap.add_argument("--no-ray", action="store_true", help="only the local pool")
    args = ap.parse_args()
    size = {"setups": args.setups, "laps": args.laps}
    runs: dict[str, list[dict]] = {"pool": [], "ray": []}

    def rounds(address: str | None) -> None:
        for _ in range(args.repeat):
            runs["pool"].append(sweep_throughput(workers=(1, 2), **size))
            if address is not None:
                runs["ray"].append(sweep_throughput(workers=(1, 2), address=address, **size))

    if args.no_ray:
        rounds(None)
    else:
        with local_ray_cluster(2) as address:
            rounds(address)
    out = {}
    for engine, rs in runs.items():
        if rs:
            quiet = [r for r in rs if _quiet(r, args.quiet_cores)]
            out[engine] = {"runs": rs, "median": _medians(rs), "median_quiet": _medians(quiet)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
