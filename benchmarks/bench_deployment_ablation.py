"""What drives the Jackal: the learned planner under each deployment, side by side.

Runs one ``lflh evaluate`` per row (challenge protocol, one trial per world; each row is
a ``--deployment`` preset, optionally with a ``--deployment-config`` file from
``benchmarks/deployments/``), then prints success, collision, timeout, time, BARN score
and the share of control steps and of distance driven in each branch of the deployment.

    python benchmarks/bench_deployment_ablation.py                 # all 300 BARN worlds
    python benchmarks/bench_deployment_ablation.py --worlds tuning --indices 0:96

Each row's results go to ``OUT/<row>/`` and are resumed from there, so an interrupted
run loses only its in-flight episodes; the printed commands regenerate any row by hand.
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
CONFIGS = HERE / "deployments"

# (row, description, extra lflh evaluate arguments)
ROWS = [
    ("network", "f_theta alone (no check, no recovery)", ["--deployment", "network"]),
    ("authors", "the authors' deployment", ["--deployment", "authors"]),
    (
        "authors_in_sight",
        "+ local goal kept in sight",
        ["--deployment", "authors", "--deployment-config", str(CONFIGS / "authors_in_sight.toml")],
    ),
    (
        "committed",
        "+ full check, slow-down, committed recoveries",
        ["--deployment", "authors", "--deployment-config", str(CONFIGS / "committed.toml")],
    ),
    (
        "no_tracking",
        "+ costmap behind the LiDAR, arc turns (full without tracking/standstill)",
        ["--deployment", "full", "--deployment-config", str(CONFIGS / "no_tracking.toml")],
    ),
    ("full", "+ path tracking, standstill hand-over (full)", ["--deployment", "full"]),
    (
        "full_no_sight",
        "full, local goal not pulled back (f_theta's trained goal)",
        ["--deployment", "full", "--deployment-config", str(CONFIGS / "full_no_sight.json")],
    ),
    (
        "full_outer",
        "full, collisions with the outer 0.508 x 0.430 m box",
        ["--deployment", "full", "--footprint", "outer"],
    ),
]
BRANCHES = (
    "network",
    "slowed",
    "slowed_tighter",
    "path_tracking",
    "turn",
    "arc_turn",
    "back_up",
    "escape",
    "stop",
)
SHORT_NAMES = ("net", "slow", "tight", "track", "turn", "arc", "back", "escape", "stop")


def _number(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", default="barn")
    parser.add_argument("--indices", default=None, help="default: every world of the set")
    parser.add_argument("--weights", default="jackal-2.0")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rows", nargs="+", default=[row for row, *_ in ROWS])
    parser.add_argument("--out", default="out/ablation")
    args = parser.parse_args()
    unknown = set(args.rows) - {row for row, *_ in ROWS}
    if unknown:
        parser.error(f"unknown rows {sorted(unknown)}; expected some of {[r for r, *_ in ROWS]}")
    summaries = []
    for row, description, extra in ROWS:
        if row not in args.rows:
            continue
        command = ["lflh", "evaluate", "--planner", "lflh", "--weights", args.weights]
        command += ["--worlds", args.worlds, "--trials", "1", "--protocol", "challenge"]
        if args.indices:
            command += ["--indices", args.indices]
        command += [*extra, "--workers", str(args.workers), "--quiet"]
        command += ["--out", str(Path(args.out) / row)]
        print(f"[{row}] {shlex.join(command)}", flush=True)
        started = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        summary = json.loads((Path(args.out) / row / "summary.json").read_text())
        summaries.append((row, description, summary, time.perf_counter() - started))

    worlds = args.worlds + (f" {args.indices}" if args.indices else "")
    print(f"\nLfLH {args.weights} on {worlds}, challenge protocol, one trial per world")
    print("(wall min: this call's; a row resumed from an earlier call costs ~0)")
    print(
        f"{'row':<17} {'runs':>5} {'success':>8} {'collision':>9} {'timeout':>8} "
        f"{'error':>6} {'time (s)':>13} {'score':>6} {'wall min':>8}  what changes"
    )
    for row, description, s, wall in summaries:
        time_text = (
            "-" if s["time_mean_s"] is None else f"{s['time_mean_s']:.1f} +- {s['time_std_s']:.1f}"
        )
        print(
            f"{row:<17} {s['runs']:>5} {_number(s['success_rate']):>8} "
            f"{_number(s['collision_rate']):>9} {_number(s['timeout_rate']):>8} "
            f"{s['errors']:>6} {time_text:>13} {_number(s['barn_score']):>6} "
            f"{wall / 60:>8.1f}  {description}"
        )
    for kind in ("steps", "distance"):
        print(f"\nshare of {'control steps' if kind == 'steps' else 'distance driven'} (%)")
        print(f"{'row':<17} " + " ".join(f"{name:>6}" for name in SHORT_NAMES))
        for row, _, s, _ in summaries:
            shares = s.get("branch_shares", {})
            values = [100.0 * shares.get(f"share_{kind}_{b}", 0.0) for b in BRANCHES]
            print(f"{row:<17} " + " ".join(f"{v:>6.1f}" for v in values))
    return 0


if __name__ == "__main__":
    sys.exit(main())
