"""Open-space data collection (LfLH Alg. 1, line 2): random exploration, recorded odometry.

The diagram::

    RandomSource(uniform) -> RandomExploration -> JackalPlant -> state ---> OdometrySensors
                                                               \\-> pose -> Lidar2D (scan)
    RandomSource(gaussian) ------------------------------------------------/  (noise)

is simulated with Drake's Simulator. ``plant="multibody"`` drives the multibody Jackal
(``JackalMultibody``: skid steering, motor limits, the diff-drive ramps) instead of the
kinematic unicycle, so that the plans record what that robot does with the policy's
commands (its slower acceleration and longer braking), as data from a real Jackal would.
The true state and both odometry sources are logged at the odometry rate. After the run
a GTSAM batch smoother fuses the pose feed and the wheel encoders
(:func:`lflh_drake.odometry.smooth_odometry`) into the trajectory that plans are cut from.
LfLH records no perception in open space; the LiDAR is wired so the ``scan`` port can be
inspected or recorded, and sees nothing but max range.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.geometry import Meshcat, Rgba
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, RandomSource, VectorLog, VectorLogSink

from lflh_drake.datasets import PLAN_DT, PLAN_LENGTH, PlanDataset, cut_plans
from lflh_drake.exploration import ExplorationConfig, exploration_preset
from lflh_drake.odometry import OdometryMeasurements, smooth_odometry
from lflh_drake.realism import PLANTS
from lflh_drake.robots import JACKAL_MULTIBODY, JackalConfig, JackalMultibodyConfig
from lflh_drake.systems.jackal_meshcat_visualizer import JackalMeshcatVisualizer
from lflh_drake.systems.jackal_multibody import JackalMultibody, add_jackal_multibody
from lflh_drake.systems.jackal_plant import JackalPlant
from lflh_drake.systems.lidar import Lidar2D
from lflh_drake.systems.odometry_sensors import OdometrySensors
from lflh_drake.systems.random_exploration import RandomExploration


@dataclass(frozen=True)
class CollectionSettings:
    """Everything that determines a collection run (and so its ``plans.npz``)."""

    max_speed: float = 2.0
    minutes: float = 10.0
    seed: int = 0
    stride: int = 25  # odometry points between plan starts (0.5 s)
    plan_length: int = PLAN_LENGTH
    robot: JackalConfig = field(default_factory=JackalConfig)
    plant: str = "kinematic"  # "kinematic" (JackalPlant) | "multibody" (JackalMultibody)
    multibody: JackalMultibodyConfig = JACKAL_MULTIBODY

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ValueError(f"plant must be one of {list(PLANTS)}, got {self.plant!r}")
        if not self.minutes > 0.0:
            raise ValueError(f"minutes must be > 0, got {self.minutes}")
        if self.seed < 0 or self.seed >= 2**32:
            raise ValueError(f"seed must be in [0, 2^32), got {self.seed}")
        if abs(1.0 / self.robot.odometry.rate_hz - PLAN_DT) > 1e-12:
            raise ValueError(f"plans are cut at dt = {PLAN_DT} s: odometry must run at 50 Hz")

    @property
    def exploration(self) -> ExplorationConfig:
        return exploration_preset(self.max_speed)

    @property
    def duration(self) -> float:
        return 60.0 * self.minutes

    def to_dict(self) -> dict:
        settings = dataclasses.asdict(self)
        settings["exploration"] = self.exploration.to_dict()
        if self.plant != "multibody":
            del settings["multibody"]  # not used
        return settings


@dataclass
class CollectionHandles:
    """The systems and loggers of a built collection diagram."""

    plant: JackalPlant | JackalMultibody
    exploration: RandomExploration
    odometry_sensors: OdometrySensors
    lidar: Lidar2D
    truth_log: VectorLogSink
    pose_log: VectorLogSink
    velocity_log: VectorLogSink
    command_log: VectorLogSink


def build_open_space_collection(
    settings: CollectionSettings,
    unit_scale_noise: np.ndarray,
    meshcat: Meshcat | None = None,
) -> tuple[Diagram, CollectionHandles]:
    """Build the collection diagram.

    ``unit_scale_noise``: two standard-normal samples that fix the run's encoder scale
    errors (see :class:`~lflh_drake.systems.odometry_sensors.OdometrySensors`).
    """
    robot = settings.robot
    exploration = settings.exploration
    odometry_period = 1.0 / robot.odometry.rate_hz
    builder = DiagramBuilder()
    if settings.plant == "multibody":
        plant = add_jackal_multibody(builder, robot, settings.multibody)
    else:
        plant = builder.AddNamedSystem("jackal", JackalPlant(robot))
    policy = builder.AddNamedSystem("random_exploration", RandomExploration(exploration, robot))
    uniforms = builder.AddNamedSystem(
        "exploration_uniforms",
        RandomSource(RandomDistribution.kUniform, 2, exploration.period),
    )
    sensors = builder.AddNamedSystem(
        "odometry_sensors", OdometrySensors(robot.odometry, unit_scale_noise)
    )
    sensor_noise = builder.AddNamedSystem(
        "odometry_noise", RandomSource(RandomDistribution.kGaussian, 5, odometry_period)
    )
    lidar = builder.AddNamedSystem("lidar", Lidar2D(robot.lidar))
    builder.Connect(uniforms.get_output_port(0), policy.GetInputPort("uniform_samples"))
    builder.Connect(policy.GetOutputPort("command"), plant.GetInputPort("command"))
    builder.Connect(plant.GetOutputPort("state"), sensors.GetInputPort("state"))
    builder.Connect(sensor_noise.get_output_port(0), sensors.GetInputPort("noise"))
    builder.Connect(plant.GetOutputPort("pose"), lidar.GetInputPort("pose"))
    builder.ExportOutput(lidar.GetOutputPort("scan"), "scan")
    builder.ExportOutput(plant.GetOutputPort("state"), "state")
    handles = CollectionHandles(
        plant=plant,
        exploration=policy,
        odometry_sensors=sensors,
        lidar=lidar,
        truth_log=LogVectorOutput(plant.GetOutputPort("state"), builder, odometry_period),
        pose_log=LogVectorOutput(
            sensors.GetOutputPort("pose_measurement"), builder, odometry_period
        ),
        velocity_log=LogVectorOutput(
            sensors.GetOutputPort("velocity_measurement"), builder, odometry_period
        ),
        command_log=LogVectorOutput(policy.GetOutputPort("command"), builder, odometry_period),
    )
    if meshcat is not None:
        visualizer = builder.AddNamedSystem("visualizer", JackalMeshcatVisualizer(meshcat))
        builder.Connect(plant.GetOutputPort("pose"), visualizer.GetInputPort("pose"))
    return builder.Build(), handles


def _log_data(log: VectorLog, samples: int) -> np.ndarray:
    return log.data().T[:samples].copy()


def run_collection(
    settings: CollectionSettings,
    progress: bool = False,
    meshcat: Meshcat | None = None,
) -> PlanDataset:
    """Simulate one collection run, smooth its odometry and cut it into plans.

    Deterministic in ``settings``: the diagram's random sources and the encoder scale
    errors are seeded from ``settings.seed``.
    """
    rng = np.random.default_rng(settings.seed)
    unit_scale_noise = rng.standard_normal(2)
    diagram, handles = build_open_space_collection(settings, unit_scale_noise, meshcat)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(settings.seed))
    handles.plant.set_initial_state(handles.plant.GetMyMutableContextFromRoot(context), np.zeros(5))
    # Error-controlled RK3 (Drake's default), with steps no longer than a sensor period.
    simulator.get_mutable_integrator().set_maximum_step_size(PLAN_DT)
    simulator.Initialize()
    if meshcat is not None:
        meshcat.StartRecording(1.0 / 0.04, False)
    chunks = np.arange(1.0, settings.duration, 1.0).tolist() + [settings.duration]
    iterator = chunks
    if progress:
        from tqdm import tqdm

        iterator = tqdm(chunks, desc=f"collect {settings.max_speed:g} m/s", unit="sim s")
    for end_time in iterator:
        simulator.AdvanceTo(end_time)
    samples = int(round(settings.duration / PLAN_DT)) + 1
    truth = _log_data(handles.truth_log.FindLog(context), samples)
    if meshcat is not None:
        meshcat.StopRecording()
        # Animations cannot add geometry over time, so the whole path is drawn once.
        trail = np.vstack([truth[:, :2].T, np.full(samples, 0.01)])
        meshcat.SetLine("/lflh/true_path", trail, 2.0, Rgba(0.1, 0.4, 0.9, 1.0))
        meshcat.PublishRecording()
    measurements = OdometryMeasurements(
        pose=_log_data(handles.pose_log.FindLog(context), samples),
        velocity=_log_data(handles.velocity_log.FindLog(context), samples),
        dt=PLAN_DT,
    )
    smoothed = smooth_odometry(measurements, settings.robot.odometry)
    trajectory = np.concatenate([smoothed.poses, smoothed.velocities], axis=1)
    plans, starts = cut_plans(trajectory, settings.plan_length, settings.stride)
    truth_plans, _ = cut_plans(truth, settings.plan_length, settings.stride)
    run_settings = settings.to_dict()
    run_settings["encoder_scale_errors"] = (
        unit_scale_noise * settings.robot.odometry.encoder_scale_std
    ).tolist()
    run_settings["estimated_encoder_scale_errors"] = smoothed.encoder_scale_errors.tolist()
    return PlanDataset(
        plans=plans,
        dt=PLAN_DT,
        max_speed=settings.max_speed,
        seed=settings.seed,
        settings=run_settings,
        truth_plans=truth_plans,
        start_times=starts * PLAN_DT,
        trajectory=trajectory,
        truth_trajectory=truth,
        odometry_pose=measurements.pose,
        odometry_velocity=measurements.velocity,
    )
