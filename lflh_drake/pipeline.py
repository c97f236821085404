"""``lflh pipeline`` and ``lflh compare``: the whole of LfLH, and the quick-start comparison.

``lflh pipeline --max-speed 2.0 --out DIR`` runs, from scratch and each into its own
sub-folder of DIR (so any stage can be inspected or re-run by hand):

    1 collect      DIR/plans/plans.npz
    2 hallucinate  DIR/hallucination/hallucinator.pt
    3 synthesize   DIR/training_set/training_set.npz
    4 train        DIR/planner.pt
    5 evaluate     DIR/evaluation/{results.csv, summary.json}

``lflh pipeline --robot quadrotor --out DIR`` does the same for the quadrotor
(:mod:`lflh_drake.uav.pipeline`).

``lflh compare`` evaluates the shipped LfLH planner against DWA on a few BARN worlds and
prints a table: the README's main job.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from lflh_drake.evaluation import (
    add_deployment_arguments,
    add_realism_arguments,
    realism_overrides_from_args,
)
from lflh_drake.hallucination.commands import PRESET_NAMES as HALLUCINATION_PRESETS
from lflh_drake.realism import PLANTS
from lflh_drake.robots import FOOTPRINTS
from lflh_drake.synthesis import add_synthesis_arguments
from lflh_drake.uav.pipeline import add_quadrotor_pipeline_arguments

JACKAL_DEFAULTS = {"minutes": 10.0, "hallucination_epochs": 60, "planner_epochs": 30}


def _stage(number: int, name: str, started: float) -> None:
    print(f"[{number}/5] {name} ({time.perf_counter() - started:.0f} s elapsed)", flush=True)


def _refuse_other_robots_options(args: argparse.Namespace) -> None:
    """A flag of the other robot's pipeline, given, would be silently ignored: refuse it."""
    for robot, actions in args.robot_only_options.items():
        if robot == args.robot:
            continue
        for action in actions:
            if getattr(args, action.dest) != action.default:
                raise ValueError(
                    f"{action.option_strings[0]} is an option of --robot {robot}, "
                    f"not of --robot {args.robot}"
                )


def run_pipeline(args: argparse.Namespace) -> int:
    _refuse_other_robots_options(args)
    if args.robot == "quadrotor":
        from lflh_drake.uav.pipeline import run_quadrotor_pipeline

        return run_quadrotor_pipeline(args)
    if args.max_speed is None:
        raise ValueError("--robot jackal needs --max-speed {0.4,1.0,2.0}")
    for key, default in JACKAL_DEFAULTS.items():
        if getattr(args, key) is None:
            setattr(args, key, default)
    from lflh_drake.datasets import save_plans
    from lflh_drake.datasets.jackal import ROBOT as JACKAL_ROBOT
    from lflh_drake.diagrams.hallucination_synthesis import synthesize_training_set
    from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
    from lflh_drake.evaluation import evaluate
    from lflh_drake.hallucination.setups import preset_configs, setup_for_robot
    from lflh_drake.hallucination.training import TrainingConfig, train_hallucinator
    from lflh_drake.planner.training import PlannerTrainingConfig, train_planner
    from lflh_drake.synthesis import synthesis_config_from_args

    out = Path(args.out)
    started = time.perf_counter()
    progress = not args.quiet
    _stage(
        1,
        f"collect {args.minutes:g} simulated min at {args.max_speed} m/s "
        f"({args.collect_plant} plant)",
        started,
    )
    plans_path = out / "plans" / "plans.npz"
    settings = CollectionSettings(
        max_speed=float(args.max_speed),
        minutes=args.minutes,
        seed=args.seed,
        plant=args.collect_plant,
    )
    save_plans(plans_path, run_collection(settings, progress=progress))
    _stage(2, f"learn hallucination g_psi ({args.hallucination_preset} preset)", started)
    model_config, decoder_config = preset_configs(
        setup_for_robot(JACKAL_ROBOT), args.hallucination_preset
    )
    hallucinator = train_hallucinator(
        plans_path,
        out / "hallucination",
        model_config,
        decoder_config,
        training=TrainingConfig(epochs=args.hallucination_epochs, seed=args.seed),
        progress=progress,
        command=args.command,
    )
    _stage(3, "synthesize LiDAR training data", started)
    synthesize_training_set(
        plans_path,
        hallucinator,
        out / "training_set",
        synthesis_config_from_args(args),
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
        command=args.command,
    )
    _stage(5, f"evaluate on {args.worlds} worlds {args.indices}", started)
    summary = evaluate(
        "lflh",
        args.worlds,
        args.indices,
        trials=1,
        protocol="challenge",
        workers=args.workers,
        out_dir=out / "evaluation",
        weights=str(planner),
        deployment=args.deployment,
        deployment_config=args.deployment_config,
        realism=args.realism,
        realism_config=realism_overrides_from_args(args),
        progress=progress,
    )
    print(
        f"done in {time.perf_counter() - started:.0f} s: success "
        f"{summary['success_rate']:.2f}, BARN score {summary['barn_score']:.3f}"
    )
    return 0


def run_compare(args: argparse.Namespace) -> int:
    from lflh_drake.diagrams.closed_loop_ugv import REALISM_LFLH_WEIGHTS
    from lflh_drake.evaluation import evaluate

    out = Path(args.out)
    weights = args.weights or REALISM_LFLH_WEIGHTS[args.realism]
    lflh_label = "LfLH " + weights.removeprefix("jackal-")
    lflh_folder = out / "lflh" / weights.removeprefix("jackal-")
    # Each deployment gets its own folder, so comparing presets never trips the resume check.
    variant = [args.deployment] if args.deployment != "full" or args.deployment_config else []
    if args.deployment_config:
        variant.append(Path(args.deployment_config).stem)
    if variant:
        lflh_label += f" ({', '.join(variant)})"
        lflh_folder = lflh_folder.with_name("-".join([lflh_folder.name, *variant]))
    lflh_options = {
        "weights": weights,
        "deployment": args.deployment,
        "deployment_config": args.deployment_config,
    }
    methods = [
        (lflh_label, "lflh", lflh_options, lflh_folder),
        ("DWA 2.0", "dwa", {"dwa_config": "fast"}, out / "dwa" / "2.0"),
        ("DWA 0.5", "dwa", {"dwa_config": "barn"}, out / "dwa" / "0.5"),
    ]
    # Each realism (and its overrides) gets its own folders too: out/lflh/2.0-jackal, ...
    realism_overrides = realism_overrides_from_args(args)
    if args.realism != "ideal" or realism_overrides:
        suffix = "-".join(
            [args.realism, *(f"{k}{v:g}" for k, v in sorted(realism_overrides.items()))]
        )
        methods = [
            (label, planner, options, folder.with_name(f"{folder.name}-{suffix}"))
            for label, planner, options, folder in methods
        ]
    rows = []
    for label, planner, options, folder in methods:
        summary = evaluate(
            planner,
            args.worlds,
            args.indices,
            trials=args.trials,
            protocol="challenge",
            workers=args.workers,
            out_dir=folder,
            footprint=args.footprint,
            realism=args.realism,
            realism_config=realism_overrides,
            progress=not args.quiet,
            progress_label=label,
            **options,
        )
        rows.append((label, summary, folder))
    trials = "one trial" if args.trials == 1 else f"{args.trials} trials"
    print(
        f"\n{args.worlds} worlds {args.indices}, challenge protocol, {trials} each, "
        f"realism {args.realism}"
    )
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
    pipeline.add_argument(
        "--robot",
        choices=("jackal", "quadrotor"),
        default="jackal",
        help="jackal: LiDAR, BARN worlds; quadrotor: depth camera, forests (Table III)",
    )
    pipeline.add_argument(
        "--max-speed", choices=["0.4", "1.0", "2.0"], help="the Jackal's preset (required)"
    )
    pipeline.add_argument("--out", required=True)
    pipeline.add_argument(
        "--minutes", type=float, default=None, help="simulated minutes (10; quadrotor 20)"
    )
    pipeline.add_argument("--hallucination-epochs", type=int, help="60; quadrotor 30")
    pipeline.add_argument("--planner-epochs", type=int, help="30; quadrotor 20")
    pipeline.add_argument("--workers", type=int, default=2)
    pipeline.add_argument("--seed", type=int, default=0)
    pipeline.add_argument("--quiet", action="store_true")
    first = len(pipeline._actions)
    pipeline.add_argument("--indices", default="0:300:10", help="worlds to evaluate")
    pipeline.add_argument(
        "--worlds", default="barn", help="'barn', 'tuning' or a world set .npz to evaluate on"
    )
    pipeline.add_argument(
        "--hallucination-preset",
        default="authors",
        choices=HALLUCINATION_PRESETS,
        help="g_psi's decoder and collision regulariser (lflh hallucinate train --preset; "
        "tight pairs with --synthesis tight)",
    )
    pipeline.add_argument(
        "--collect-plant",
        default="kinematic",
        choices=list(PLANTS),
        help="the robot the open-space data is driven with (default kinematic; "
        "multibody: the Jackal of --realism jackal)",
    )
    add_deployment_arguments(pipeline)
    add_realism_arguments(pipeline)
    add_synthesis_arguments(pipeline)
    jackal_only = pipeline._actions[first:]
    first = len(pipeline._actions)
    add_quadrotor_pipeline_arguments(pipeline)
    quadrotor_only = pipeline._actions[first:]
    pipeline.set_defaults(
        func=run_pipeline,
        robot_only_options={"jackal": jackal_only, "quadrotor": quadrotor_only},
    )

    compare = verbs.add_parser("compare", help="shipped LfLH planner vs DWA on BARN worlds")
    compare.add_argument(
        "--weights",
        default=None,
        help="LfLH planner file or shipped name (default jackal-2.0; jackal-2.1 under "
        "--realism jackal)",
    )
    compare.add_argument("--indices", default="0:300:60")
    compare.add_argument("--worlds", default="barn", help="'barn', 'tuning' or a world set .npz")
    compare.add_argument(
        "--trials", type=int, default=1, help="runs per world (the paper's protocol: 3)"
    )
    compare.add_argument(
        "--footprint", default="barn", choices=sorted(FOOTPRINTS), help="the monitor's box"
    )
    add_deployment_arguments(compare)
    add_realism_arguments(compare)
    compare.add_argument("--workers", type=int, default=2)
    compare.add_argument("--out", default="out/compare")
    compare.add_argument("--quiet", action="store_true")
    compare.set_defaults(func=run_compare)
