"""Reconstruction targets of the shipped hallucinators on plans they never saw.

    python benchmarks/bench_hallucination.py --minutes 4 --seed 7
    python benchmarks/bench_hallucination.py --models quadrotor-2.0 \
        --plans out/uav/ego-5-seed1/plans.npz

Jackal models: collects new open-space plans with a seed the hallucinators never saw.
Quadrotor models: a flight takes minutes of wall time to simulate, so they are evaluated
on a plans file of another seed given with ``--plans`` (``lflh uav collect --minutes 5
--seed 1 --out out/uav/ego-5-seed1``). Runs ``evaluate_hallucinator`` (what ``lflh
hallucinate eval`` runs) and prints the metrics with the issue's targets: cross-track
reconstruction at most 1/3 of the no-obstacle baseline, total reconstruction at most 1/2,
valid fraction at least 0.9.

With the closeness columns (issue 12): how deep the decoder's re-plans sink into its
safety distance (``sink`` p50 / p90, m), how near the obstacles come to the recorded
plan's centre line (``dist`` p50) and to the robot's box (``gap`` p10 / p50), and the
share of sets each synthesis filter keeps: ``valid`` is the model's own check, ``c0.5``
the authors' (0.5 m from the centre line), ``box5cm`` the ``tight`` one (5 cm from the
box). ``--models`` also takes hallucinator.pt paths; ``--plans`` also serves Jackal
models (instead of a fresh collection):

    python benchmarks/bench_hallucination.py --plans out/tight-decoder/plans7/plans.npz \
        --models jackal-2.0 out/tight-decoder/v-C-tight-0.6/hallucinator.pt
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
from lflh_drake.hallucination.setups import load_plans_for
from lflh_drake.hallucination.training import evaluate_hallucinator, load_hallucinator
from lflh_drake.models import resolve_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=4.0)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--models", nargs="+", default=["jackal-1.0", "jackal-2.0"])
    parser.add_argument("--plans", default=None, help="held-out plans.npz (quadrotor models)")
    args = parser.parse_args()
    header = (
        f"{'model':>20} {'plans':>6} {'recon':>7} {'no-obs':>7} {'ratio':>6} "
        f"{'x-recon':>8} {'x-no-obs':>8} {'x-ratio':>7} {'valid':>6} {'c0.5':>5} "
        f"{'box5cm':>6} {'safety':>6} {'sink50':>6} {'sink90':>6} {'dist50':>6} "
        f"{'gap10':>6} {'gap50':>6} {'eval s':>7}"
    )
    print(header)
    for name in args.models:
        hallucinator = load_hallucinator(resolve_model(name, "hallucinator"))
        label = Path(name).parent.name if name.endswith(".pt") else name
        if args.plans is not None:
            _, plans = load_plans_for(args.plans, hallucinator.encoder.config, name)
        elif hallucinator.encoder.config.robot == "jackal":
            max_speed = float(hallucinator.provenance.get("max_speed", name.split("-")[-1]))
            plans = run_collection(
                CollectionSettings(max_speed=max_speed, minutes=args.minutes, seed=args.seed)
            )
        else:
            parser.error(f"{name} is a {hallucinator.encoder.config.robot} model: give --plans")
        started = time.perf_counter()
        m = evaluate_hallucinator(hallucinator, plans, seed=args.seed)
        elapsed = time.perf_counter() - started
        ratio = m["recon_rmse_m"] / m["no_obstacle_rmse_m"]
        cross = m["recon_cross_track_rmse_m"] / m["no_obstacle_cross_track_rmse_m"]
        planar = {
            key: f"{m[key]:>{width}.{digits}f}" if key in m else f"{'-':>{width}}"
            for key, width, digits in (
                ("centre_valid_fraction", 5, 2),
                ("footprint_valid_fraction", 6, 2),
                ("footprint_gap_p10_m", 6, 3),
                ("footprint_gap_p50_m", 6, 3),
            )
        }
        print(
            f"{label:>20} {m['n_plans']:>6d} {m['recon_rmse_m']:>7.3f} "
            f"{m['no_obstacle_rmse_m']:>7.3f} {ratio:>6.2f} "
            f"{m['recon_cross_track_rmse_m']:>8.3f} {m['no_obstacle_cross_track_rmse_m']:>8.3f} "
            f"{cross:>7.2f} {m['valid_fraction']:>6.2f} {planar['centre_valid_fraction']} "
            f"{planar['footprint_valid_fraction']} {hallucinator.decoder_config.clearance:>6.2f} "
            f"{m['decoder_sink_p50_m']:>6.3f} {m['decoder_sink_p90_m']:>6.3f} "
            f"{m['obstacle_distance_p50_m']:>6.3f} {planar['footprint_gap_p10_m']} "
            f"{planar['footprint_gap_p50_m']} {elapsed:>7.1f}"
        )
    print("targets: ratio <= 0.50, x-ratio <= 0.33 (aim 0.20), valid >= 0.90")


if __name__ == "__main__":
    main()
