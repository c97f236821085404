"""Wall time of open-space collection per simulated minute, for each preset.

    python benchmarks/bench_collect.py --minutes 2

Runs the whole ``run_collection`` (Drake simulation, GTSAM smoothing, plan cutting) on
one core and prints seconds of wall time per simulated minute.
"""

from __future__ import annotations

import argparse
import time

from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
from lflh_drake.exploration import EXPLORATION_PRESETS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=2.0, help="simulated minutes per run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{'preset':>8} {'sim min':>8} {'plans':>6} {'wall s':>8} {'wall s / sim min':>17}")
    for preset in sorted(EXPLORATION_PRESETS):
        settings = CollectionSettings(max_speed=float(preset), minutes=args.minutes, seed=args.seed)
        started = time.perf_counter()
        dataset = run_collection(settings)
        wall = time.perf_counter() - started
        print(
            f"{preset:>8} {args.minutes:>8.1f} {len(dataset):>6d} {wall:>8.2f} "
            f"{wall / args.minutes:>17.2f}"
        )


if __name__ == "__main__":
    main()
