"""Latency and rates: the sensor sampler, the actuation delay (exact, with jitter), the
realism presets' errors, and a `jackal` run that does not depend on the integrator step."""

import argparse
import json
import math

import numpy as np
import pytest
from navigation_test_systems import (
    make_pure_pursuit,
    make_straight_line_global_planner,
    world_set_with_cylinders,
)
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ZeroOrderHold

from lflh_drake.diagrams.closed_loop_ugv import EpisodeSettings, run_episode
from lflh_drake.evaluation import (
    EvaluationError,
    add_evaluate_parser,
    evaluate,
    read_results,
    realism_overrides_from_args,
)
from lflh_drake.realism import (
    LatencyConfig,
    LatencyError,
    RealismError,
    jitter_draw,
    realism_config,
    release_time,
)
from lflh_drake.systems.actuation_delay import ActuationDelay
from lflh_drake.systems.sensor_sampler import SensorSampler

CONTROL_PERIOD = 0.04  # s, the LfLH planner's
SCAN_PERIOD = 0.02  # s, 50 Hz


class TimeSignal(LeafSystem):
    """Outputs (t, t, t) as a pose and (t, 0) as a state."""

    def __init__(self) -> None:
        super().__init__()
        self.DeclareVectorOutputPort("pose", 3, self._pose)
        self.DeclareVectorOutputPort("state", 2, self._state)

    def _pose(self, context, output: BasicVector) -> None:
        output.SetFromVector(np.full(3, context.get_time()))

    def _state(self, context, output: BasicVector) -> None:
        output.SetFromVector([context.get_time(), 0.0])


def delay_loop(latency: LatencyConfig, seed: int = 0):
    """time -> sampler -> a discrete 'planner' (a 25 Hz hold of the sampled state, so its
    command v is the capture time it decided from) -> the delay."""
    builder = DiagramBuilder()
    signal = builder.AddSystem(TimeSignal())
    sampler = builder.AddSystem(SensorSampler(latency.scan_period, state_size=2))
    planner = builder.AddSystem(ZeroOrderHold(CONTROL_PERIOD, 2))
    delay = builder.AddSystem(ActuationDelay(latency, CONTROL_PERIOD))
    builder.Connect(signal.GetOutputPort("pose"), sampler.GetInputPort("pose"))
    builder.Connect(signal.GetOutputPort("state"), sampler.GetInputPort("state"))
    builder.Connect(sampler.GetOutputPort("state"), planner.get_input_port())
    builder.Connect(planner.get_output_port(), delay.GetInputPort("command"))  # v = capture
    builder.Connect(sampler.GetOutputPort("capture_time"), delay.GetInputPort("capture_time"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    delay.set_seed(delay.GetMyMutableContextFromRoot(context), seed)
    simulator.Initialize()
    return simulator, sampler, delay


def released_captures(latency: LatencyConfig, duration: float, step: float = 0.001):
    """(time, v) whenever the delay's output changes, sampled every ``step`` s."""
    simulator, _, delay = delay_loop(latency)
    context = simulator.get_mutable_context()
    changes, last = [], 0.0
    for t in np.arange(step, duration, step):
        simulator.AdvanceTo(t)
        v = delay.GetOutputPort("command").Eval(delay.GetMyContextFromRoot(context))[0]
        if v != last:
            changes.append((context.get_time(), v))
            last = v
    return np.array(changes)


def test_sampler_holds_the_latest_capture_and_its_time():
    simulator, sampler, _ = delay_loop(LatencyConfig())
    context = simulator.get_mutable_context()
    simulator.AdvanceTo(0.05)
    sampler_context = sampler.GetMyContextFromRoot(context)
    assert sampler.GetOutputPort("capture_time").Eval(sampler_context)[0] == pytest.approx(0.04)
    np.testing.assert_allclose(sampler.GetOutputPort("pose").Eval(sampler_context), 0.04)
    assert sampler.GetOutputPort("state").Eval(sampler_context)[0] == pytest.approx(0.04)


def test_delay_is_exactly_as_configured():
    latency = LatencyConfig(delay=0.1, jitter=0.0)
    changes = released_captures(latency, 0.5, step=0.0025)
    # Each command (v = the capture time it was decided from) appears exactly 0.1 s after
    # that capture: sampled every 2.5 ms, the change shows at the first sample at or after
    # the release, which is the release itself (both are multiples of 2.5 ms).
    assert len(changes) >= 8
    np.testing.assert_allclose(changes[:, 0] - changes[:, 1], 0.1, atol=1e-9)
    # the planner decides every 40 ms from the previous 50 Hz capture (0, 0.02, 0.06, ...)
    np.testing.assert_allclose(np.diff(changes[:, 1]), CONTROL_PERIOD, atol=1e-9)
    assert changes[0, 1] > 0.0  # the capture at t = 0 makes the command 0: no change


def test_jittered_delays_lie_in_the_band_keep_order_and_differ():
    latency = LatencyConfig(delay=0.1, jitter=0.015)
    changes = released_captures(latency, 1.0)
    delays = changes[:, 0] - changes[:, 1]
    # the output is sampled every 1 ms, so a release shows up to 1 ms late
    assert np.all(delays >= 0.1 - 0.015 - 1e-9) and np.all(delays <= 0.1 + 0.015 + 0.001)
    assert np.ptp(delays) > 0.01
    assert np.all(np.diff(changes[:, 0]) > 0.0)
    # the draws are a function of (seed, index), uniform in the band
    draws = np.array([jitter_draw(7, k, 0.015) for k in range(2000)])
    assert np.all(np.abs(draws) <= 0.015) and abs(draws.mean()) < 0.001
    assert jitter_draw(7, 3, 0.015) == jitter_draw(7, 3, 0.015) != jitter_draw(8, 3, 0.015)
    assert release_time(1.0, 1.2, 0.1, 0.0) == 1.2  # never overtakes the previous one


def test_impossible_latencies_and_unknown_presets_are_clear_errors():
    LatencyConfig(delay=0.06, jitter=0.0).check(CONTROL_PERIOD)  # the shortest possible
    with pytest.raises(LatencyError, match="one planner period plus one scan period"):
        LatencyConfig(delay=0.1, jitter=0.05).check(CONTROL_PERIOD)
    with pytest.raises(LatencyError, match="jitter"):
        LatencyConfig(jitter=-0.01)
    with pytest.raises(LatencyError, match="lidar_rate_hz"):
        LatencyConfig(lidar_rate_hz=0.0)
    with pytest.raises(LatencyError, match="impossible"):
        ActuationDelay(LatencyConfig(delay=0.03), CONTROL_PERIOD)
    with pytest.raises(RealismError, match="unknown realism 'gazebo'"):
        realism_config("gazebo")
    with pytest.raises(RealismError, match="ground_friction"):
        realism_config("jackal", {"ground_friction": 0.0})
    with pytest.raises(RealismError, match="need --realism jackal"):
        realism_config("ideal", {"delay": 0.2})
    with pytest.raises(RealismError, match="unknown realism override"):
        realism_config("jackal", {"latency": 0.2})
    with pytest.raises(ValueError, match="impossible"):
        EpisodeSettings(planner="lflh", realism="jackal", realism_overrides=(("delay", 0.05),))
    jackal = realism_config("jackal", {"delay": 0.2, "ground_friction": 0.8})
    assert jackal.plant == "multibody" and jackal.latency.delay == 0.2
    assert jackal.multibody.ground_friction == 0.8
    assert realism_config("ideal").latency is None
    assert jackal.odometry and not realism_config("jackal", {"odometry": 0}).odometry


@pytest.fixture(scope="module")
def slalom_world_set():
    # two posts the pure-pursuit robot passes close to on its way from (-2.25, 3) to
    # (-2.25, 13)
    return world_set_with_cylinders([np.array([[-1.85, 6.0], [-2.65, 9.0]])])


def test_jackal_run_does_not_depend_on_the_integrator_step(slalom_world_set):
    results = [
        run_episode(
            EpisodeSettings(realism="jackal", max_step=max_step, lidar_noise_std=0.001),
            slalom_world_set,
            planner_factory=make_pure_pursuit,
            global_planner_factory=make_straight_line_global_planner,
        )
        for max_step in (0.02, 0.005)
    ]
    coarse, fine = results
    assert coarse.reason == fine.reason == "goal"
    assert fine.time_s == pytest.approx(coarse.time_s, rel=0.02)
    # every input of the discrete plant changes at events only: the runs are the same
    np.testing.assert_allclose(coarse.states[-1], fine.states[-1], atol=1e-9)
    assert math.isfinite(coarse.min_clearance_m) and coarse.min_clearance_m < 1.0


# --------------------------------------------------------------------------- --realism


class NanPlanner(LeafSystem):
    """Commands NaN: the multibody plant's state turns non-finite (a physics failure)."""

    def __init__(self) -> None:
        super().__init__()
        self.DeclareVectorInputPort("scan", 720)
        self.DeclareVectorInputPort("state", 5)
        self.DeclareAbstractInputPort("global_path", AbstractValue.Make(np.zeros((0, 2))))
        state = self.DeclareDiscreteState(np.full(2, np.nan))
        self.DeclarePeriodicDiscreteUpdateEvent(0.04, 0.0, lambda context, state: None)
        self.DeclareStateOutputPort("command", state)


def make_nan_planner() -> NanPlanner:
    return NanPlanner()


def _evaluate(out_dir, **options):
    return evaluate(
        worlds="barn",
        indices=[0],
        out_dir=out_dir,
        time_limit=1.0,
        progress=False,
        planner_factory=options.pop("planner_factory", make_pure_pursuit),
        global_planner_factory=make_straight_line_global_planner,
        **options,
    )


def test_realism_is_recorded_and_part_of_the_resume_identity(tmp_path):
    summary = _evaluate(tmp_path, realism="jackal", realism_config={"delay": 0.12})
    assert summary["runs"] == 1 and summary["errors"] == 0
    settings = json.loads((tmp_path / "settings.json").read_text())
    assert settings["realism"] == "jackal" and settings["realism_config"] == {"delay": 0.12}
    assert settings["realism_resolved"]["plant"] == "multibody"
    assert settings["realism_resolved"]["latency"]["delay"] == 0.12
    for change in (
        {"realism": "ideal", "realism_config": None},
        {"realism_config": {"delay": 0.2}},
    ):
        options = {"realism": "jackal", "realism_config": {"delay": 0.12}, **change}
        with pytest.raises(EvaluationError, match="other settings.*realism"):
            _evaluate(tmp_path, **options)
    # a folder from before --realism (no key) resumes as ideal
    ideal = tmp_path / "ideal"
    _evaluate(ideal)
    settings = json.loads((ideal / "settings.json").read_text())
    for key in ("realism", "realism_config", "realism_resolved"):
        settings.pop(key)
    (ideal / "settings.json").write_text(json.dumps(settings))
    assert _evaluate(ideal)["skipped_done_runs"] == 1
    with pytest.raises(EvaluationError, match="realism"):
        _evaluate(ideal, realism="jackal")


def test_realism_errors_before_any_run(tmp_path):
    with pytest.raises(EvaluationError, match="realism must be one of"):
        _evaluate(tmp_path, realism="gazebo")
    with pytest.raises(EvaluationError, match="impossible"):
        _evaluate(tmp_path, realism="jackal", realism_config={"delay": 0.02})
    with pytest.raises(EvaluationError, match="ground_friction must be > 0"):
        _evaluate(tmp_path, realism="jackal", realism_config={"ground_friction": 0.0})
    assert not (tmp_path / "results.csv").exists()


def test_a_physics_failure_is_an_error_row(tmp_path):
    summary = _evaluate(tmp_path, realism="jackal", planner_factory=make_nan_planner)
    assert summary["runs"] == 1 and summary["errors"] == 1
    (row,) = read_results(tmp_path / "results.csv")
    # Drake's own check of the servo input catches this one before the state diverges
    assert row["error"].startswith(("RuntimeError", "PhysicsError")) and "NaN" in row["error"]


def test_cli_realism_flags_reach_the_settings(tmp_path):
    parser = argparse.ArgumentParser()
    add_evaluate_parser(parser.add_subparsers())
    args = parser.parse_args(
        ["evaluate", "--planner", "dwa", "--out", str(tmp_path), "--realism", "jackal"]
        + ["--latency", "0.15", "--latency-jitter", "0.02", "--friction", "0.8"]
    )
    assert args.realism == "jackal"
    assert realism_overrides_from_args(args) == {
        "delay": 0.15,
        "jitter": 0.02,
        "ground_friction": 0.8,
    }
    with pytest.raises(SystemExit):
        parser.parse_args(["evaluate", "--planner", "dwa", "--out", "x", "--realism", "gz"])
