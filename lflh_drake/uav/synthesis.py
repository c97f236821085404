"""The quadrotor's depth training data (LfLH Alg. 1, lines 5-12, in 3D): plans + learned
hallucination -> depth images.

For every plan p (frame P: gravity-aligned, origin at its first position, x along the
body's heading; ``lflh_drake.datasets.quadrotor``) g_psi samples ``sets_per_plan``
obstacle sets of 15 ellipsoids; a set that comes within ``clearance`` (c = 0.6 m, the body
sphere's) of any point of p is dropped. Each kept set gets ``random_obstacles`` extra
ellipsoids ahead of the camera whose distance grows with the speed (outside a sector of
length |v| x ``random_keep_out_time`` around the direction of flight, as the authors'
code keeps them out of the way; also c away from p), and the ground plane at the flight
height (the plan's first altitude above the forest's ground, from the plans file's
trajectory). The depth image is rendered by the camera's own ray caster
(:func:`lflh_drake.depth_rendering.render_depth`) from p's first pose: the body's z axis
is the thrust direction a(0) + g, its heading P's x axis (the body's recorded yaw, which
the controller turns toward the velocity), and the camera sits on the body as
``DepthCameraConfig`` says. The stage has no dynamics, so there is no diagram: it calls
the ray caster that the ``DepthCamera`` system evaluates directly, on batches of plans
spread over spawned processes.

Images are rendered at the planner's camera preset (160 x 120 by default: ~1 ms each,
where 640 x 480 costs ~15x more) and stored after :func:`~lflh_drake.planner.depth_planner
.depth_network_input` (2 x 2 min-pooling: 80 x 60, the whole 79 x 64 deg field of view).
The authors cut 128 x 128 from larger renders; keeping the full width instead keeps the
obstacles beside the plan that a 2.5 s plan turns around, and 80 x 60 keeps the CNN cheap
enough to train on two CPU cores. A pillar 0.25 m wide at 5 m still spans ~2 input
columns.

Training-set schema (``DIR/training_set.npz``, written by ``lflh uav synthesize``):

======================  ===============  ==============================================
key                     shape            meaning
======================  ===============  ==============================================
``depth``               (S, h, w) f2     network input depth (m) from the plan's start
``local_goals``         (S, 3) f4        :func:`quadrotor_local_goal` toward the flight's
                                         goal, or toward where the flight was
                                         ``future_horizon`` s later (:func:`local_goals`;
                                         P, m)
``velocities``          (S, 3) f4        v(0) in P (m/s)
``angular_velocities``  (S, 3) f4        the body's angular velocity at t = 0 in P
                                         (rad/s), from the attitude's rate
``plan_index``          (S,) i8          which plan each sample came from
``plan_times``          (T,) f8          times (s) of the stored plan samples
``plan_positions``      (n, T, 3) f4     every plan's positions at ``plan_times`` (P, m)
``plan_velocities``     (n, T, 3) f4     and velocities (m/s)
``plan_accelerations``  (n, T, 3) f4     and accelerations (m/s^2)
``obstacle_centers``    (S, K, 3) f4     each sample's ellipsoids (P, m; NaN unused)
``obstacle_semi_axes``  (S, K, 3) f4
``ground_z``            (S,) f4          the ground plane's height in P (m)
``settings``            () str           JSON of the synthesis settings
======================  ===============  ==============================================
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from lflh_drake.datasets.common import PlanFileError
from lflh_drake.depth_rendering import render_depth
from lflh_drake.geometry3d import Obstacles3D, sphere_clearance
from lflh_drake.planner.depth_planner import (
    DepthPlannerConfig,
    depth_network_input,
    quadrotor_local_goal,
)
from lflh_drake.robots import QUADROTOR

TRAINING_SET_NAME = "training_set.npz"
_MAX_OBSTACLES = 20  # slots stored per sample (15 hallucinated + 5 random)
_E3 = np.array([0.0, 0.0, 1.0])
LOCAL_GOALS = ("flight", "plan", "future")


@dataclass(frozen=True)
class UavSynthesisConfig:
    """Settings of the depth synthesis; the paper's and the authors' values where they
    have them."""

    sets_per_plan: int = 8
    random_obstacles: int = 5
    random_radius: tuple[float, float] = (1.0, 4.5)  # m, horizontal distance of centres
    random_half_angle: float = float(np.deg2rad(45.0))  # rad, about x: the camera's view
    random_height: tuple[float, float] = (-1.0, 1.0)  # m, centre z in P
    random_semi_axes_low: tuple[float, float, float] = (0.2, 0.2, 0.2)  # m
    random_semi_axes_high: tuple[float, float, float] = (0.5, 0.5, 1.5)  # m
    random_keep_out_time: float = 1.0  # s: the sector ahead is |v| x this long
    random_keep_out_half_angle: float = float(np.deg2rad(60.0))  # rad, about v's heading
    random_attempts: int = 20
    clearance: float = 0.6  # m, c: the body sphere's clearance
    # Flight height where the plans file has no trajectory (Ego-Planner's 1.5 m).
    default_flight_height: float = 1.5  # m
    plan_stride: int = 5  # stored plan samples: every 5th, 0.025 s
    attitude_rate_step: int = 4  # samples (0.02 s) of the attitude's finite difference
    # "flight": the local goal on the straight line to the goal the flight was heading
    # for, as deployment computes it; "plan": along the plan itself; "future": on the
    # straight line to where the flight was future_horizon s after the plan's start (a
    # hindsight goal for flights without goals, --policy random: along the 2.5 s plan
    # itself the goal would give the plan away and f_theta would not need the image).
    local_goal: str = "flight"
    future_horizon: float = 3.5  # s, for local_goal "future"
    planner: DepthPlannerConfig = field(default_factory=DepthPlannerConfig)

    def __post_init__(self) -> None:
        if self.local_goal not in LOCAL_GOALS:
            raise ValueError(
                f"UavSynthesisConfig.local_goal must be one of {', '.join(LOCAL_GOALS)}, "
                f"got {self.local_goal!r}"
            )
        if not self.future_horizon > 0.0:
            raise ValueError(
                f"UavSynthesisConfig.future_horizon must be > 0 s, got {self.future_horizon}"
            )
        if self.sets_per_plan < 1:
            raise ValueError(f"sets_per_plan must be >= 1, got {self.sets_per_plan}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> UavSynthesisConfig:
        values = dict(values)
        values["planner"] = DepthPlannerConfig.from_dict(values["planner"])
        for key in ("random_radius", "random_height"):
            values[key] = tuple(values[key])
        for key in ("random_semi_axes_low", "random_semi_axes_high"):
            values[key] = tuple(values[key])
        return cls(**values)


def body_attitude(acceleration_P: np.ndarray, heading_P: np.ndarray | None = None) -> np.ndarray:
    """R_PB (3, 3): the body's z axis along the thrust direction a + g e3 (a the
    acceleration in P, m/s^2), its x axis the horizontal ``heading_P`` (default P's x)
    projected normal to it, as the SE(3) controller's desired attitude."""
    heading = np.array([1.0, 0.0, 0.0]) if heading_P is None else np.asarray(heading_P, float)
    b3 = np.asarray(acceleration_P, dtype=float) + QUADROTOR.gravity * _E3
    b3 = b3 / np.linalg.norm(b3)
    b2 = np.cross(b3, heading)
    b2 = b2 / np.linalg.norm(b2)
    return np.column_stack([np.cross(b2, b3), b2, b3])


def _log_rotation(R: np.ndarray) -> np.ndarray:
    """The rotation vector of R (rad), for angles below pi."""
    angle = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    scale = 0.5 if angle < 1e-9 else angle / (2.0 * np.sin(angle))
    return scale * axis


def plan_angular_velocity(
    plan: np.ndarray, dt: float, yaw: np.ndarray | None = None, step: int = 4
) -> np.ndarray:
    """(3,) the body's angular velocity at the plan's start, in P (rad/s): the rate of
    :func:`body_attitude` between samples 0 and ``step`` (the thrust direction from the
    plan's accelerations, the heading from ``yaw`` (N,) relative to the first, or fixed
    where None)."""
    headings = [np.array([1.0, 0.0, 0.0])] * 2
    if yaw is not None:
        turn = yaw[step] - yaw[0]
        headings[1] = np.array([np.cos(turn), np.sin(turn), 0.0])
    R0 = body_attitude(plan[0, 6:9], headings[0])
    R1 = body_attitude(plan[step, 6:9], headings[1])
    return _log_rotation(R1 @ R0.T) / (step * dt)


def camera_pose_in_plan_frame(plan: np.ndarray, config: DepthPlannerConfig) -> np.ndarray:
    """X_PC (4, 4): the camera at the plan's first pose (body attitude from a(0) + g)."""
    X_PB = np.eye(4)
    X_PB[:3, :3] = body_attitude(plan[0, 6:9])
    return X_PB @ config.camera.X_BC.GetAsMatrix4()


def within_clearance(points: np.ndarray, ellipsoids: np.ndarray, clearance: float) -> bool:
    """Whether any of ``ellipsoids`` (K, 6) comes within ``clearance`` (m) of any of
    ``points`` (P, 3): :func:`~lflh_drake.geometry3d.sphere_clearance` < clearance, with
    the pairs that two bounds decide left out of its bisection.

    With n = |p - c|_A (the ellipsoid's norm, sum of ((p - c)_i / a_i)^2 under the root),
    the distance from an outside point to the surface lies between min(a) (n - 1) (every
    surface point q has |p - q| >= min(a) |p - q|_A >= min(a) (n - 1)) and
    |p - c| (1 - 1 / n) (the surface point on the segment to the centre).
    """
    if len(ellipsoids) == 0:
        return False
    offsets = points[:, None, :] - ellipsoids[None, :, :3]  # (P, K, 3)
    norm = np.sqrt(((offsets / ellipsoids[None, :, 3:]) ** 2).sum(axis=2))
    upper = np.linalg.norm(offsets, axis=2) * (1.0 - 1.0 / np.maximum(norm, 1e-12))
    if ((norm <= 1.0) | (upper < clearance)).any():
        return True
    near = ellipsoids[None, :, 3:].min(axis=2) * (norm - 1.0) < clearance
    for k in np.flatnonzero(near.any(axis=0)):
        solid = Obstacles3D(np.zeros((0, 5)), np.zeros((0, 7)), ellipsoids[k : k + 1])
        if sphere_clearance(points[near[:, k]], solid).min() < clearance:
            return True
    return False


def sample_random_obstacles(
    plan: np.ndarray, config: UavSynthesisConfig, rng: np.random.Generator
) -> np.ndarray:
    """(R, 6) extra ellipsoids (centre, semi-axes) ahead of the camera, kept out of the
    sector the speed will sweep and c off the plan; fewer if the attempts run out."""
    velocity = plan[0, 3:6]
    speed = float(np.linalg.norm(velocity))
    keep_out = speed * config.random_keep_out_time
    flight_heading = np.arctan2(velocity[1], velocity[0]) if speed > 1e-3 else 0.0
    low, high = np.array(config.random_semi_axes_low), np.array(config.random_semi_axes_high)
    kept = []
    for _ in range(config.random_obstacles):
        for _ in range(config.random_attempts):
            radius = rng.uniform(*config.random_radius)
            bearing = rng.uniform(-config.random_half_angle, config.random_half_angle)
            semi_axes = rng.uniform(low, high)
            center = np.array(
                [
                    radius * np.cos(bearing),
                    radius * np.sin(bearing),
                    rng.uniform(*config.random_height),
                ]
            )
            off_heading = abs(np.angle(np.exp(1j * (bearing - flight_heading))))
            if radius < keep_out + semi_axes[:2].max() and off_heading < (
                config.random_keep_out_half_angle
            ):
                continue
            candidate = np.concatenate([center, semi_axes])
            if not within_clearance(plan[:, :3], candidate[None], config.clearance):
                kept.append(candidate)
                break
    return np.array(kept).reshape(-1, 6)


@dataclass
class PlanSamples:
    """The kept samples of one plan."""

    depth: list[np.ndarray]  # network inputs (h, w)
    ellipsoids: list[np.ndarray]  # (K, 6) each
    dropped: int


def synthesize_plan(
    plan: np.ndarray,
    centers: np.ndarray,
    semi_axes: np.ndarray,
    ground_z: float,
    config: UavSynthesisConfig,
    rng: np.random.Generator,
) -> PlanSamples:
    """Depth samples of one (N, 9) plan from its hallucinated sets ``centers``,
    ``semi_axes`` (S, K, 3) in P; ``ground_z`` the ground's height in P (m)."""
    X_PC = camera_pose_in_plan_frame(plan, config.planner)
    camera = config.planner.camera
    out = PlanSamples([], [], 0)
    for set_centers, set_axes in zip(centers, semi_axes, strict=True):
        hallucinated = np.concatenate([set_centers, set_axes], axis=1)
        if within_clearance(plan[:, :3], hallucinated, config.clearance):
            out.dropped += 1
            continue
        ellipsoids = np.vstack([hallucinated, sample_random_obstacles(plan, config, rng)])
        scene = Obstacles3D(np.zeros((0, 5)), np.zeros((0, 7)), ellipsoids, ground_z)
        depth = render_depth(X_PC, camera, scene)
        out.depth.append(depth_network_input(depth, config.planner)[0, 0].numpy())
        out.ellipsoids.append(ellipsoids)
    return out


def flight_heights(dataset, default: float) -> np.ndarray:  # noqa: ANN001
    """(n,) each plan's first altitude above the ground (z = 0 in W), from the plans
    file's trajectory, or ``default`` where it has none."""
    if dataset.trajectory is None or dataset.start_times is None or dataset.times is None:
        return np.full(len(dataset), default)
    rows = np.searchsorted(dataset.times, dataset.start_times - 1e-9)
    return dataset.trajectory[np.clip(rows, 0, len(dataset.times) - 1), 2]


def plan_yaws(dataset) -> np.ndarray | None:  # noqa: ANN001
    """(n, N) the body's yaw along each plan (rad), from the trajectory; None without."""
    if dataset.trajectory is None or dataset.start_times is None or dataset.times is None:
        return None
    rows = np.searchsorted(dataset.times, dataset.start_times - 1e-9)
    index = np.clip(rows[:, None] + np.arange(dataset.plans.shape[1]), 0, len(dataset.times) - 1)
    return np.unwrap(dataset.trajectory[index, 9], axis=1)


def flight_goals(dataset) -> np.ndarray | None:  # noqa: ANN001
    """(n, 3) the global goal each plan's flight was heading for, in the plan's frame P
    (m): the last goal issued before the plan's start; None where the plans file has no
    goals (``--policy random``) or no trajectory."""
    if dataset.goals is None or len(dataset.goals) == 0 or dataset.trajectory is None:
        return None
    if dataset.start_times is None or dataset.times is None:
        return None
    rows = np.searchsorted(dataset.times, dataset.start_times - 1e-9)
    rows = np.clip(rows, 0, len(dataset.times) - 1)
    issued = np.searchsorted(dataset.goals[:, 0], dataset.start_times + 1e-9, side="right") - 1
    if (issued < 0).any():
        return None
    offset = dataset.goals[issued, 1:4] - dataset.trajectory[rows, 0:3]
    return _offsets_in_plan_frame(offset, dataset.trajectory[rows, 9])


def _offsets_in_plan_frame(offset_W: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(n, 3) W offsets from each plan's start expressed in its P (yawed by ``yaw``)."""
    cos, sin = np.cos(yaw), np.sin(yaw)
    return np.column_stack(
        [
            cos * offset_W[:, 0] + sin * offset_W[:, 1],
            -sin * offset_W[:, 0] + cos * offset_W[:, 1],
            offset_W[:, 2],
        ]
    )


def future_positions(dataset, horizon: float, source: str = "plans file") -> np.ndarray:  # noqa: ANN001
    """(n, 3) where each plan's flight was ``horizon`` (s) after the plan's start, in the
    plan's frame P (m), from the plans file's trajectory; clipped at the end of the
    flight segment the plan lies in (the trajectory's end without segments). Raises
    :class:`PlanFileError` naming ``source`` where the file has no trajectory."""
    if dataset.trajectory is None or dataset.start_times is None or dataset.times is None:
        raise PlanFileError(
            f"{source}: local goal 'future' needs the whole flight ('trajectory', 'times', "
            "'start_times', as lflh uav collect writes them); this file has none"
        )
    last = len(dataset.times) - 1
    rows = np.clip(np.searchsorted(dataset.times, dataset.start_times - 1e-9), 0, last)
    later = np.searchsorted(dataset.times, dataset.start_times + horizon - 1e-9)
    ends = np.full(len(rows), last)
    if dataset.segments is not None and len(dataset.segments) > 0:
        segment = np.searchsorted(dataset.segments[:, 0], rows, side="right") - 1
        ends = dataset.segments[np.clip(segment, 0, None), 1] - 1
    later = np.minimum(later, ends)
    offset = dataset.trajectory[later, 0:3] - dataset.trajectory[rows, 0:3]
    return _offsets_in_plan_frame(offset, dataset.trajectory[rows, 9])


def local_goals(  # noqa: ANN001
    dataset, config: UavSynthesisConfig, source: str = "plans file"
) -> np.ndarray:
    """(n, 3) each plan's local goal in P, by ``config.local_goal``:
    :func:`quadrotor_local_goal` on the straight line to its flight's global goal (what
    deployment gives f_theta) for ``"flight"`` where the plans file has goals, or to
    :func:`future_positions` for ``"future"``; else (``"plan"``, or ``"flight"`` without
    goals) along the plan. ``source`` names the plans file in errors."""
    distance = config.planner.local_goal_distance
    if config.local_goal == "future":
        goals = future_positions(dataset, config.future_horizon, source)
    elif config.local_goal == "flight":
        goals = flight_goals(dataset)
    else:
        goals = None
    if goals is None:
        return np.stack([quadrotor_local_goal(p[:, :3], distance) for p in dataset.plans])
    return np.stack([quadrotor_local_goal(np.stack([np.zeros(3), g]), distance) for g in goals])


def _synthesize_chunk(job: tuple) -> list[tuple]:
    plans, centers, semi_axes, ground, indices, config_dict, seed = job
    from lflh_drake.runs import limit_torch_threads

    limit_torch_threads()
    config = UavSynthesisConfig.from_dict(config_dict)
    rows = []
    for plan, plan_centers, plan_axes, plan_ground, index in zip(
        plans, centers, semi_axes, ground, indices, strict=True
    ):
        rng = np.random.default_rng([seed, int(index)])
        samples = synthesize_plan(plan, plan_centers, plan_axes, plan_ground, config, rng)
        rows.append((int(index), samples))
    return rows


def synthesize_depth_training_set(
    plans_path: str | os.PathLike,
    hallucinator_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: UavSynthesisConfig | None = None,
    workers: int = 2,
    seed: int = 0,
    progress: bool = True,
    max_plans: int | None = None,
) -> Path:
    """Write ``out_dir/training_set.npz`` (schema above), ``settings.json`` and
    ``examples.png``; returns the training set's path.

    g_psi samples in this process; plans are rendered in ``workers`` spawned processes,
    each plan seeded by (seed, plan index), so the result does not depend on ``workers``.
    ``max_plans`` keeps only the first plans (for quick runs).
    """
    from lflh_drake.datasets import load_quadrotor_plans
    from lflh_drake.hallucination.sampling import sample_obstacle_sets
    from lflh_drake.hallucination.training import load_hallucinator
    from lflh_drake.io import atomic_write_json, atomic_write_npz
    from lflh_drake.models.cards import file_sha256

    started = time.perf_counter()
    config = config or UavSynthesisConfig()
    dataset = load_quadrotor_plans(plans_path)
    # Before any rendering: a plans file that cannot give the chosen goals fails at once.
    goals = local_goals(dataset, config, str(plans_path))
    hallucinator = load_hallucinator(hallucinator_path)
    if hallucinator.encoder.config.dim != 3:
        raise ValueError(
            f"{hallucinator_path}: a {hallucinator.encoder.config.dim}D hallucinator; "
            "lflh uav synthesize needs a 3D (quadrotor) one"
        )
    count = len(dataset) if max_plans is None else min(max_plans, len(dataset))
    plans = dataset.plans[:count]
    ground = -flight_heights(dataset, config.default_flight_height)[:count]
    yaws = plan_yaws(dataset)
    rng = np.random.default_rng(seed)
    centers, semi_axes = sample_obstacle_sets(hallucinator, plans, config.sets_per_plan, rng)

    chunk = max(1, min(64, count // (8 * max(workers, 1))))
    jobs = [
        (
            plans[i : i + chunk],
            centers[i : i + chunk],
            semi_axes[i : i + chunk],
            ground[i : i + chunk],
            np.arange(i, min(i + chunk, count)),
            config.to_dict(),
            seed,
        )
        for i in range(0, count, chunk)
    ]
    results: list[tuple] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=count, desc="uav synthesize", unit="plan")
    if workers > 1:
        from lflh_drake.runs import init_worker

        context = get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=context, initializer=init_worker) as pool:
            for rows in pool.map(_synthesize_chunk, jobs):
                results.extend(rows)
                if bar is not None:
                    bar.update(len(rows))
    else:
        for job in jobs:
            rows = _synthesize_chunk(job)
            results.extend(rows)
            if bar is not None:
                bar.update(len(rows))
    if bar is not None:
        bar.close()

    plan_index = np.array([i for i, s in results for _ in s.depth], dtype=np.int64)
    if plan_index.size == 0:
        raise ValueError(
            f"{plans_path}: every obstacle set came within c = {config.clearance} m of its "
            "plan; no training samples (is the hallucinator trained?)"
        )
    depth = np.stack([d for _, s in results for d in s.depth]).astype(np.float16)
    ellipsoids = np.full((len(plan_index), _MAX_OBSTACLES, 6), np.nan, dtype=np.float32)
    for row, e in enumerate(e for _, s in results for e in s.ellipsoids):
        ellipsoids[row, : len(e)] = e[:_MAX_OBSTACLES]
    dropped = sum(s.dropped for _, s in results)
    chosen = plans[plan_index]
    omegas = np.stack(
        [
            plan_angular_velocity(
                p, dataset.dt, None if yaws is None else yaws[i], config.attitude_rate_step
            )
            for i, p in enumerate(plans)
        ]
    )
    times = np.arange(0, plans.shape[1], config.plan_stride) * dataset.dt
    stored = plans[:, :: config.plan_stride]
    wall = time.perf_counter() - started
    out_dir = Path(out_dir)
    settings = {
        "synthesis": config.to_dict(),
        "plans": str(plans_path),
        "plans_sha256": file_sha256(plans_path),
        "hallucinator": str(hallucinator_path),
        "hallucinator_sha256": file_sha256(hallucinator_path),
        "seed": seed,
        "workers": workers,
        "plans_used": count,
        "sets_kept": int(len(plan_index)),
        "sets_dropped": int(dropped),
        "wall_time_s": wall,
    }
    out_path = out_dir / TRAINING_SET_NAME
    atomic_write_npz(
        out_path,
        depth=depth,
        local_goals=goals[plan_index].astype(np.float32),
        velocities=chosen[:, 0, 3:6].astype(np.float32),
        angular_velocities=omegas[plan_index].astype(np.float32),
        plan_index=plan_index,
        plan_times=times,
        plan_positions=stored[..., 0:3].astype(np.float32),
        plan_velocities=stored[..., 3:6].astype(np.float32),
        plan_accelerations=stored[..., 6:9].astype(np.float32),
        obstacle_centers=ellipsoids[..., :3],
        obstacle_semi_axes=ellipsoids[..., 3:],
        ground_z=ground[plan_index].astype(np.float32),
        settings=np.array(json.dumps(settings, sort_keys=True)),
    )
    atomic_write_json(out_dir / "settings.json", settings)
    save_examples_png(out_dir / "examples.png", out_path)
    return out_path


def save_examples_png(path: str | os.PathLike, training_set: str | os.PathLike) -> None:
    """A grid of eight training images with their plans projected into the camera."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from lflh_drake.io import atomic_savefig

    with np.load(training_set, allow_pickle=False) as archive:
        settings = json.loads(str(archive["settings"]))
        planner = DepthPlannerConfig.from_dict(settings["synthesis"]["planner"])
        count = archive["depth"].shape[0]
        rows = np.linspace(0, count - 1, min(8, count)).astype(int)
        depth = archive["depth"][rows].astype(np.float32)
        plan_index = archive["plan_index"][rows]
        positions = archive["plan_positions"][plan_index]
        accelerations = archive["plan_accelerations"][plan_index, 0]
    camera = planner.camera
    top, _, left, _ = planner.crop
    figure, axes = plt.subplots(2, 4, figsize=(12, 4.6), squeeze=False)
    for k, axis in enumerate(axes.ravel()):
        axis.set_axis_off()
        if k >= len(rows):
            continue
        image = axis.imshow(depth[k], cmap="viridis_r", vmin=0.0, vmax=planner.max_depth)
        # The plan as the camera saw it: the attitude follows from a(0).
        plan = np.zeros((1, 9))
        plan[0, 6:9] = accelerations[k]
        X_CP = np.linalg.inv(camera_pose_in_plan_frame(plan, planner))
        p_C = X_CP[:3, :3] @ positions[k].T + X_CP[:3, 3:4]
        ahead = p_C[2] > 0.1
        u = (camera.fx * p_C[0, ahead] / p_C[2, ahead] + camera.cx - left) / planner.pool - 0.5
        v = (camera.fy * p_C[1, ahead] / p_C[2, ahead] + camera.cy - top) / planner.pool - 0.5
        axis.plot(u, v, "r-", lw=1.5)
        axis.set_xlim(-0.5, depth.shape[2] - 0.5)
        axis.set_ylim(depth.shape[1] - 0.5, -0.5)
        axis.set_title(f"sample {rows[k]} (plan {plan_index[k]})", fontsize=8)
    figure.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8, label="depth (m)")
    atomic_savefig(figure, path, dpi=90)
    plt.close(figure)
