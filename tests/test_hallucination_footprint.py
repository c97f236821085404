"""Tight hallucinations: the footprint gap and its regulariser, the presets and their
command-line flags, and the closeness metrics of ``lflh hallucinate eval``."""

import json

import numpy as np
import pytest
import torch

from lflh_drake.cli import main
from lflh_drake.datasets import save_plans
from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
from lflh_drake.footprint import disc_distances
from lflh_drake.geometry import Obstacles2D
from lflh_drake.hallucination import commands
from lflh_drake.hallucination.losses import (
    collision_loss,
    exact_ellipse_distances,
    footprint_gaps,
)
from lflh_drake.hallucination.model import HallucinationConfig
from lflh_drake.hallucination.setups import PRESETS, SETUPS, preset_configs
from lflh_drake.robots import JACKAL
from lflh_drake.synthesis import footprint_hits

BOX = JACKAL.footprint  # 0.508 x 0.430 m


@pytest.fixture(scope="module")
def plans_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("plans") / "plans.npz"
    save_plans(path, run_collection(CollectionSettings(max_speed=2.0, minutes=1.0, seed=5)))
    return path


def random_poses_and_discs(count: int, seed: int):
    rng = np.random.default_rng(seed)
    poses = np.column_stack(
        [rng.uniform(-0.5, 0.5, count), rng.uniform(-0.5, 0.5, count), rng.uniform(-3, 3, count)]
    )
    centers = rng.uniform(-1.2, 1.2, (count, 2))
    radii = rng.uniform(0.1, 0.5, count)
    return poses, centers, radii


def test_footprint_gap_of_discs_matches_the_exact_box_distance():
    poses, centers, radii = random_poses_and_discs(300, seed=0)
    gaps = footprint_gaps(
        torch.tensor(poses)[:, None],
        BOX,
        torch.tensor(centers)[:, None],
        torch.tensor(radii)[:, None, None].expand(-1, 1, 2),
    )[:, 0, 0].numpy()
    expected = np.array(
        [
            disc_distances(p, BOX, c[None], r)[0]
            for p, c, r in zip(poses, centers, radii, strict=True)
        ]
    )
    outside = expected > 0.0
    np.testing.assert_allclose(gaps[outside], expected[outside], atol=1e-8)
    # Overlaps are negative.
    assert np.all(gaps[~outside] < 0.0) and (~outside).sum() > 10


def test_footprint_gap_of_ellipses_matches_the_nearest_box_outline_point():
    rng = np.random.default_rng(3)
    poses, centers, _ = random_poses_and_discs(100, seed=3)
    semi_axes = rng.uniform(0.1, 0.5, (100, 2))
    gaps = footprint_gaps(
        torch.tensor(poses)[:, None],
        BOX,
        torch.tensor(centers)[:, None],
        torch.tensor(semi_axes)[:, None],
    )[:, 0, 0].numpy()
    # The box's outline, corners included, 0.5 mm apart, in each pose's frame.
    half = 0.5 * np.array(BOX)
    side = np.linspace(-1.0, 1.0, 1001)
    outline = np.concatenate(
        [
            np.column_stack([side * half[0], np.full_like(side, sign * half[1])])
            for sign in (-1.0, 1.0)
        ]
        + [
            np.column_stack([np.full_like(side, sign * half[0]), side * half[1]])
            for sign in (-1.0, 1.0)
        ]
    )
    cos_yaw, sin_yaw = np.cos(poses[:, 2:]), np.sin(poses[:, 2:])
    world = np.stack(
        [
            poses[:, :1] + cos_yaw * outline[:, 0] - sin_yaw * outline[:, 1],
            poses[:, 1:2] + sin_yaw * outline[:, 0] + cos_yaw * outline[:, 1],
        ],
        axis=-1,
    )  # (100, M, 2)
    nearest = (
        exact_ellipse_distances(
            torch.tensor(world), torch.tensor(centers)[:, None], torch.tensor(semi_axes)[:, None]
        )
        .amin(dim=(1, 2))
        .numpy()
    )
    apart = nearest > 0.0
    assert apart.sum() > 40 and (~apart).sum() > 5
    np.testing.assert_allclose(gaps[apart], nearest[apart], atol=1e-6)
    assert np.all(gaps[~apart] < 0.0)


def test_footprint_gap_agrees_with_the_synthesis_filter():
    # footprint_hits (the synthesis' tight filter) flags an ellipse within the margin of
    # the swept box: the gap says the same away from the margin's +-1 cm.
    rng = np.random.default_rng(1)
    plan = np.zeros((125, 3))
    plan[:, 0] = np.linspace(0.0, 2.5, 125)
    plan[:, 2] = 0.1 * np.sin(np.linspace(0.0, 3.0, 125))
    centers = np.column_stack([rng.uniform(0.0, 2.5, 200), rng.uniform(-1.0, 1.0, 200)])
    semi_axes = rng.uniform(0.15, 0.45, (200, 2))
    gaps = footprint_gaps(
        torch.tensor(plan)[None], BOX, torch.tensor(centers)[None], torch.tensor(semi_axes)[None]
    )[0].amin(dim=0)
    hits = footprint_hits(plan, Obstacles2D(centers, semi_axes, np.zeros(200)), BOX, 0.05)
    clear = np.abs(gaps.numpy() - 0.05) > 0.01
    np.testing.assert_array_equal(hits[clear], gaps.numpy()[clear] < 0.05)
    assert hits[clear].any() and not hits[clear].all()


def test_footprint_collision_loss_by_hand():
    # One pose at the origin heading +x, a disc of radius 0.2 beside the box's left side:
    # the gap is 0.1 m; with c = 0.15 the loss is 0.05^2.
    poses = torch.zeros((1, 1, 3), dtype=torch.float64)
    centers = torch.tensor([[[0.0, 0.215 + 0.1 + 0.2]]], dtype=torch.float64)
    semi_axes = torch.full((1, 1, 2), 0.2, dtype=torch.float64)
    loss = collision_loss(poses, centers, semi_axes, 0.15, 0.0, footprint=BOX)
    np.testing.assert_allclose(loss.numpy(), [0.05**2], atol=1e-6)
    # The centre-line loss of the same set: 0.515 - 0.2 = 0.315 m from the centre.
    centre = collision_loss(poses[..., :2], centers, semi_axes, 0.4, 0.0)
    np.testing.assert_allclose(centre.numpy(), [0.085**2], atol=1e-9)


def test_exact_distances_and_footprint_gaps_pass_gradcheck():
    rng = np.random.default_rng(2)
    points = torch.tensor(rng.uniform(-1.0, 1.0, (2, 4, 2)), requires_grad=True)
    centers = torch.tensor(rng.uniform(-0.3, 0.3, (2, 3, 2)), requires_grad=True)
    semi_axes = torch.tensor(rng.uniform(0.2, 0.4, (2, 3, 2)), requires_grad=True)
    assert torch.autograd.gradcheck(exact_ellipse_distances, (points, centers, semi_axes))
    poses = torch.tensor(
        np.concatenate([rng.uniform(-0.2, 0.2, (2, 4, 2)), rng.uniform(-1, 1, (2, 4, 1))], -1),
        requires_grad=True,
    )
    far = torch.tensor(rng.uniform(0.6, 0.9, (2, 3, 2)), requires_grad=True)

    def gaps(poses, centers, semi_axes):
        return footprint_gaps(poses, BOX, centers, semi_axes)

    assert torch.autograd.gradcheck(gaps, (poses, far, semi_axes))


def test_presets_and_config_validation():
    jackal, quadrotor = SETUPS["jackal"], SETUPS["quadrotor"]
    model, decoder = preset_configs(jackal, "authors")
    assert model is jackal.model and decoder is jackal.decoder
    model, decoder = preset_configs(jackal, "tight")
    assert model.footprint == BOX and model.clearance == 0.05
    assert decoder.clearance == 0.6 and decoder.collision_weight == 5.0
    # Everything else stays the robot's.
    assert decoder.smoothness_weight == jackal.decoder.smoothness_weight
    assert model.lambda_collision == jackal.model.lambda_collision
    with pytest.raises(ValueError, match="'tight' is defined for \\['jackal'\\]"):
        preset_configs(quadrotor, "tight")
    with pytest.raises(ValueError, match="unknown hallucination preset"):
        preset_configs(jackal, "loose")
    assert tuple(PRESETS) == commands.PRESET_NAMES
    with pytest.raises(ValueError, match="footprint"):
        HallucinationConfig(dim=3, footprint=BOX)
    with pytest.raises(ValueError, match="footprint"):
        HallucinationConfig(footprint=(0.5, -0.1))
    restored = HallucinationConfig.from_dict(json.loads(json.dumps(model.to_dict())))
    assert restored == model and HallucinationConfig().footprint is None


def test_cli_tight_preset_records_its_settings_and_metrics(plans_file, tmp_path, capsys):
    out = tmp_path / "tight"
    args = ["hallucinate", "train", "--plans", str(plans_file), "--out", str(out)]
    args += ["--epochs", "1", "--max-plans", "40", "--quiet", "--no-plot", "--preset", "tight"]
    args += ["--safety-distance", "0.55", "--decoder-collision", "exact"]
    assert main(args) == 0
    settings = json.loads((out / "hallucinator.json").read_text())["settings"]
    assert settings["decoder"]["clearance"] == 0.55
    assert settings["decoder"]["collision_model"] == "exact"
    assert settings["decoder"]["collision_weight"] == 5.0
    assert settings["model"]["footprint"] == list(BOX) and settings["model"]["clearance"] == 0.05
    metrics_path = tmp_path / "metrics.json"
    eval_args = ["hallucinate", "eval", "--hallucinator", str(out / "hallucinator.pt")]
    eval_args += ["--plans", str(plans_file), "--out", str(metrics_path), "--max-plans", "12"]
    assert main([*eval_args, "--quiet", "--no-plot"]) == 0
    metrics = json.loads(metrics_path.read_text())
    for key in ("centre_valid_fraction", "footprint_valid_fraction", "valid_fraction"):
        assert 0.0 <= metrics[key] <= 1.0, key
    assert metrics["obstacle_distance_p10_m"] <= metrics["obstacle_distance_p50_m"]
    assert metrics["footprint_gap_p10_m"] <= metrics["footprint_gap_p50_m"]
    # The box is wider than a point: its gap is at most the centre line's distance less
    # its half-width.
    assert metrics["footprint_gap_p50_m"] <= metrics["obstacle_distance_p50_m"] - 0.2
    assert metrics["decoder_sink_p50_m"] <= metrics["decoder_sink_p90_m"]
    # This model's own validity is the box's at c = 5 cm: the tight filter's.
    assert metrics["valid_fraction"] == metrics["footprint_valid_fraction"]
    assert "footprint_valid_fraction" in capsys.readouterr().out
    # Flags override the preset (here the authors'): a centre-line regulariser at 0.4 m.
    centre = tmp_path / "centre"
    args = ["hallucinate", "train", "--plans", str(plans_file), "--out", str(centre)]
    args += ["--epochs", "1", "--max-plans", "20", "--quiet", "--no-plot"]
    assert main([*args, "--collision-footprint", "centre", "--clearance", "0.4"]) == 0
    model = json.loads((centre / "hallucinator.json").read_text())["settings"]["model"]
    assert model["footprint"] is None and model["clearance"] == 0.4
