"""Random forests: generation time per preset, the geometry and file round trip, goal
sampling, and the size of the pictures.

    python benchmarks/bench_forests.py [--seeds 5]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from lflh_drake.forests import (
    FOREST_PRESETS,
    generate_forest,
    load_forest,
    random_free_point,
    save_forest,
)
from lflh_drake.forests.plotting import save_forest_html, save_forest_png


def _timed(function, *args):
    started = time.perf_counter()
    result = function(*args)
    return result, time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    os.environ.setdefault("DRAKE_ALLOW_NETWORK", "meshcat")
    generate_forest("ego", 0)  # warm-up
    columns = ["preset  ", " pillars", " rings", " generate ms (med, min)", " draws/pillar"]
    columns += [" obstacles ms", " save+load ms", " goal ms", " png s", " html MB"]
    print(" ".join(columns))
    with tempfile.TemporaryDirectory() as folder:
        for name in FOREST_PRESETS:
            times, forest = [], None
            for seed in range(args.seeds):
                forest, elapsed = _timed(generate_forest, name, seed)
                times.append(elapsed)
            _, obstacles_time = _timed(forest.to_obstacles)
            path = Path(folder) / f"{name}.npz"
            started = time.perf_counter()
            save_forest(path, forest)
            loaded = load_forest(path)
            file_time = time.perf_counter() - started
            rng = np.random.default_rng(0)
            started, previous = time.perf_counter(), loaded.start
            for _ in range(20):
                previous = random_free_point(
                    loaded, rng, 0.5, away_from=previous, min_separation=20.0
                )
            goal_time = (time.perf_counter() - started) / 20
            _, png_time = _timed(save_forest_png, forest, Path(folder) / f"{name}.png")
            html = save_forest_html(forest, Path(folder) / f"{name}.html")
            print(
                f"{name:8} {len(forest.pillars):8d} {len(forest.rings):6d} "
                f"{1e3 * np.median(times):17.1f} {1e3 * min(times):5.1f} "
                f"{forest.settings['pillar_draws'] / len(forest.pillars):13.2f} "
                f"{1e3 * obstacles_time:13.1f} {1e3 * file_time:13.1f} {1e3 * goal_time:8.1f} "
                f"{png_time:6.2f} {html.stat().st_size / 1e6:8.2f}"
            )
    print(f"(median and min over seeds 0..{args.seeds - 1}; goal: >= 20 m from the previous)")


if __name__ == "__main__":
    main()
