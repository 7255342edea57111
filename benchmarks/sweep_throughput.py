"""Sweep throughput on the local pool and on a local Ray cluster, 1 and 2 workers (JSON on stdout).

    python benchmarks/sweep_throughput.py --setups 4 --laps 2

The same figures as `promod bench --json` (sweep_laps_per_s_pool, sweep_laps_per_s_ray, the
speed-ups), with the sizes as options. Starts and ends its own Ray cluster on 127.0.0.1.
"""

import argparse
import json

from promod.sweep.throughput import local_ray_cluster, sweep_throughput


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setups", type=int, default=4)
    ap.add_argument("--laps", type=int, default=2)
    ap.add_argument("--no-ray", action="store_true", help="only the local pool")
    args = ap.parse_args()
    out = {"pool": sweep_throughput(workers=(1, 2), setups=args.setups, laps=args.laps)}
    if not args.no_ray:
        with local_ray_cluster(2) as address:
            out["ray"] = sweep_throughput(workers=(1, 2), address=address, setups=args.setups, laps=args.laps)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
