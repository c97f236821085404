"""``lflh pipeline`` and ``lflh compare``: the whole of LfLH, and the quick-start comparison.

``lflh pipeline --max-speed 2.0 --out DIR`` runs, from scratch and each into its own
sub-folder of DIR (so any stage can be inspected or re-run by hand):

    1 collect      DIR/plans/plans.npz
    2 hallucinate  DIR/hallucination/hallucinator.pt
    3 synthesize   DIR/training_set/training_set.npz
    4 train        DIR/planner.pt
    5 evaluate     DIR/evaluation/{results.csv, summary.json}

``lflh compare`` evaluates the shipped LfLH planner against DWA on a few BARN worlds and
prints a table: the README's main job.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def _stage(number: int, name: str, started: float) -> None:
    print(f"[{number}/5] {name} ({time.perf_counter() - started:.0f} s elapsed)", flush=True)


def run_pipeline(args: argparse.Namespace) -> int:
    from lflh_drake.datasets import save_plans
    from lflh_drake.diagrams.hallucination_synthesis import synthesize_training_set
    from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
    from lflh_drake.evaluation import evaluate
    from lflh_drake.hallucination.training import TrainingConfig, train_hallucinator
    from lflh_drake.planner.training import PlannerTrainingConfig, train_planner

    out = Path(args.out)
    started = time.perf_counter()
    progress = not args.quiet
    _stage(1, f"collect {args.minutes:g} simulated min at {args.max_speed} m/s", started)
    plans_path = out / "plans" / "plans.npz"
    settings = CollectionSettings(
        max_speed=float(args.max_speed), minutes=args.minutes, seed=args.seed
    )
    save_plans(plans_path, run_collection(settings, progress=progress))
    _stage(2, "learn hallucination g_psi", started)
    hallucinator = train_hallucinator(
        plans_path,
        out / "hallucination",
        training=TrainingConfig(epochs=args.hallucination_epochs, seed=args.seed),
        progress=progress,
    )
    _stage(3, "synthesize LiDAR training data", started)
    synthesize_training_set(
        plans_path,
        hallucinator,
        out / "training_set",
        workers=args.workers,
        seed=args.seed,
        progress=progress,
    )
    _stage(4, "learn the planner f_theta", started)
    planner = train_planner(
        out / "training_set",
        out / "planner.pt",
        PlannerTrainingConfig(epochs=args.planner_epochs, seed=args.seed),
        progress=progress,
    )
    _stage(5, f"evaluate on BARN worlds {args.indices}", started)
    summary = evaluate(
        "lflh",
        "barn",
        args.indices,
        trials=1,
        protocol="challenge",
        workers=args.workers,
        out_dir=out / "evaluation",
        weights=str(planner),
        progress=progress,
    )
    print(
        f"done in {time.perf_counter() - started:.0f} s: success "
        f"{summary['success_rate']:.2f}, BARN score {summary['barn_score']:.3f}"
    )
    return 0


def run_compare(args: argparse.Namespace) -> int:
    from lflh_drake.evaluation import evaluate

    out = Path(args.out)
    methods = [
        ("LfLH " + args.weights.removeprefix("jackal-"), "lflh", {"weights": args.weights}),
        ("DWA 2.0", "dwa", {"dwa_config": "fast"}),
        ("DWA 0.5", "dwa", {"dwa_config": "barn"}),
    ]
    rows = []
    for label, planner, options in methods:
        folder = out / label.split()[0].lower() / label.split()[-1]
        summary = evaluate(
            planner,
            "barn",
            args.indices,
            trials=1,
            protocol="challenge",
            workers=args.workers,
            out_dir=folder,
            progress=not args.quiet,
            **options,
        )
        rows.append((label, summary, folder))
    print(f"\nBARN challenge protocol, worlds {args.indices}, one trial each")
    # Wall time of this invocation: runs resumed from an earlier one cost nothing here.
    print(f"{'method':<16} {'success':>8} {'time (s)':>14} {'BARN score':>11} {'wall (min)':>11}")
    for label, summary, _ in rows:
        time_text = (
            "-"
            if summary["time_mean_s"] is None
            else f"{summary['time_mean_s']:.1f} +- {summary['time_std_s']:.1f}"
        )
        print(
            f"{label:<16} {summary['success_rate']:>8.2f} {time_text:>14} "
            f"{summary['barn_score']:>11.3f} {summary['wall_s'] / 60.0:>11.1f}"
        )
    from lflh_drake.reporting import load_result_sets, plot_per_world_times, save_figure

    sets = load_result_sets(
        [{"label": label, "path": str(f / "results.csv")} for label, _, f in rows]
    )
    figure_path = save_figure(
        plot_per_world_times(sets, reference="DWA 2.0"), out / "per_world_time.png"
    )
    print(f"wrote {figure_path}")
    return 0


def add_pipeline_parsers(verbs: argparse._SubParsersAction) -> None:
    pipeline = verbs.add_parser(
        "pipeline", help="collect -> hallucinate -> synthesize -> train -> evaluate"
    )
    pipeline.add_argument("--max-speed", required=True, choices=["0.4", "1.0", "2.0"])
    pipeline.add_argument("--out", required=True)
    pipeline.add_argument("--minutes", type=float, default=10.0)
    pipeline.add_argument("--hallucination-epochs", type=int, default=60)
    pipeline.add_argument("--planner-epochs", type=int, default=30)
    pipeline.add_argument("--indices", default="0:300:10", help="BARN worlds to evaluate")
    pipeline.add_argument("--workers", type=int, default=2)
    pipeline.add_argument("--seed", type=int, default=0)
    pipeline.add_argument("--quiet", action="store_true")
    pipeline.set_defaults(func=run_pipeline)

    compare = verbs.add_parser("compare", help="shipped LfLH planner vs DWA on BARN worlds")
    compare.add_argument("--weights", default="jackal-2.0")
    compare.add_argument("--indices", default="0:300:60")
    compare.add_argument("--workers", type=int, default=2)
    compare.add_argument("--out", default="out/compare")
    compare.add_argument("--quiet", action="store_true")
    compare.set_defaults(func=run_compare)
