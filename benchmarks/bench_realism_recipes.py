"""Which training recipe survives ``--realism jackal``: open-space data and action lead.

Issue 11, item 6, the LfLH way: the learned planner is re-trained for the realistic loop
instead of patching its deployment. Each recipe is (collection plant, action lead, training
seed): the open-space plans are collected on the ``kinematic`` or the ``multibody`` Jackal
(``lflh collect --plant``), synthesized with the shipped hallucinator and the labels taken
``lead`` seconds along each plan (``lflh synthesize --action-lead``), and f_theta is trained
(``lflh planner train --seed``). Each row is then evaluated with ``lflh evaluate
--realism jackal`` (and ``--realism ideal`` with ``--ideal``) on tuning worlds, never on
BARN. Rows may add a ``--deployment-config`` from ``benchmarks/deployments/``.

    python benchmarks/bench_realism_recipes.py                     # tuning worlds 0:96:2
    python benchmarks/bench_realism_recipes.py --rows shipped kin-0.2-s0 --ideal

Every stage goes to ``OUT/`` and is reused or resumed from there; the printed commands
regenerate any row by hand.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
LATENCY_CONFIG = str(HERE / "deployments" / "latency_0.1.toml")

# row -> (collection plant or None for the shipped planner, lead s, seed, evaluate extras)
ROWS: dict[str, tuple[str | None, float, int, list[str]]] = {
    "shipped": (None, 0.1, 0, []),
    "kin-0.1-s1": ("kinematic", 0.1, 1, []),
    "kin-0.2-s0": ("kinematic", 0.2, 0, []),
    "kin-0.2-s1": ("kinematic", 0.2, 1, []),
    "kin-0.3-s0": ("kinematic", 0.3, 0, []),
    "mb-0.2-s0": ("multibody", 0.2, 0, []),
    "mb-0.2-s1": ("multibody", 0.2, 1, []),
    "shipped+latency": (None, 0.1, 0, ["--deployment-config", LATENCY_CONFIG]),
    "kin-0.2-s0+latency": ("kinematic", 0.2, 0, ["--deployment-config", LATENCY_CONFIG]),
}


def _run(command: list[str]) -> None:
    print(f"  {shlex.join(command)}", flush=True)
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)


def _planner(row: str, out: Path, minutes: float) -> str:
    """Train the row's planner (each stage skipped where its file exists); its path."""
    plant, lead, seed, _ = ROWS[row]
    if plant is None:
        return "jackal-2.0"
    plans = out / f"plans-{plant}" / "plans.npz"
    if not plans.is_file():
        _run(
            ["lflh", "collect", "--max-speed", "2.0", "--minutes", f"{minutes:g}"]
            + ["--seed", "0", "--plant", plant, "--out", str(plans.parent), "--quiet"]
        )
    training_set = out / f"set-{plant}-lead{lead:g}"
    if not (training_set / "training_set.npz").is_file():
        _run(
            ["lflh", "synthesize", "--plans", str(plans), "--hallucinator", "jackal-2.0"]
            + ["--action-lead", f"{lead:g}", "--seed", "0", "--out", str(training_set)]
            + ["--quiet"]
        )
    planner = out / "planners" / f"{row.split('+')[0]}.pt"
    if not planner.is_file():
        _run(
            ["lflh", "planner", "train", "--data", str(training_set), "--out", str(planner)]
            + ["--seed", str(seed), "--quiet"]
        )
    return str(planner)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", default="tuning")
    parser.add_argument("--indices", default="0:96:2")
    parser.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    parser.add_argument("--minutes", type=float, default=10.0, help="collected sim minutes")
    parser.add_argument("--ideal", action="store_true", help="also evaluate --realism ideal")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="out/realism-recipes")
    args = parser.parse_args()
    if args.worlds == "barn":
        parser.error("choose recipes on tuning worlds (or a generated set), not on BARN")
    out = Path(args.out)
    realisms = ["jackal", "ideal"] if args.ideal else ["jackal"]
    table = []
    for row in args.rows:
        print(f"[{row}]", flush=True)
        weights = _planner(row, out, args.minutes)
        for realism in realisms:
            folder = out / "evaluations" / f"{row}-{realism}"
            started = time.perf_counter()
            _run(
                ["lflh", "evaluate", "--planner", "lflh", "--weights", weights]
                + ["--worlds", args.worlds, "--indices", args.indices, "--trials", "1"]
                + ["--protocol", "challenge", "--realism", realism, *ROWS[row][3]]
                + ["--workers", str(args.workers), "--quiet", "--out", str(folder)]
            )
            summary = json.loads((folder / "summary.json").read_text())
            table.append((row, realism, summary, time.perf_counter() - started))

    print(f"\n{args.worlds} worlds {args.indices}, challenge protocol, one trial per world")
    print(
        f"{'row':<19} {'realism':<7} {'runs':>5} {'success':>8} {'collision':>9} "
        f"{'time (s)':>13} {'score':>6} {'f_theta steps':>13} {'dist':>6} {'wall min':>8}"
    )
    for row, realism, s, wall in table:
        shares = s.get("branch_shares", {})
        time_text = (
            "-" if s["time_mean_s"] is None else f"{s['time_mean_s']:.1f} +- {s['time_std_s']:.1f}"
        )
        print(
            f"{row:<19} {realism:<7} {s['runs']:>5} {s['success_rate']:>8.3f} "
            f"{s['collision_rate']:>9.3f} {time_text:>13} {s['barn_score']:>6.3f} "
            f"{shares.get('share_steps_network', 0.0):>13.3f} "
            f"{shares.get('share_distance_network', 0.0):>6.3f} {wall / 60:>8.1f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
