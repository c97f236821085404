"""f_theta: inputs, augmentation, files."""

import numpy as np
import pytest
import torch

from lflh_drake.planner.model import (
    PlannerConfig,
    PlannerFileError,
    PlannerNetwork,
    load_planner,
    mirror,
    planner_inputs,
    save_planner,
)


def test_inputs_normalise_and_treat_inf_as_max_range():
    config = PlannerConfig()
    scan = np.full(720, np.inf)
    scan[0], scan[1] = 1.25, np.nan
    inputs = planner_inputs(scan[None], [[3.0, 4.0]], [[1.0, -2.0]], config)
    assert inputs.shape == (1, 724)
    np.testing.assert_allclose(inputs[0, 0].item(), 0.5)
    np.testing.assert_allclose(inputs[0, 1:720].numpy(), 1.0)
    np.testing.assert_allclose(inputs[0, 720:].numpy(), [0.6, 0.8, 0.5, -0.5], rtol=1e-6)


def test_mirror_flips_scan_goal_and_omega():
    scans = torch.arange(720.0)[None]
    out = mirror(
        scans, torch.tensor([[1.0, 2.0]]), torch.tensor([[0.5, 1.0]]), torch.tensor([[0.4, -0.3]])
    )
    assert out[0][0, 0].item() == 719.0
    np.testing.assert_allclose(out[1].numpy(), [[1.0, -2.0]])
    np.testing.assert_allclose(out[2].numpy(), [[0.5, -1.0]])
    np.testing.assert_allclose(out[3].numpy(), [[0.4, 0.3]])


def test_network_output_is_bounded_and_files_round_trip(tmp_path):
    network = PlannerNetwork()
    actions = network(torch.randn(64, 724) * 100)
    assert torch.all(actions.abs() <= network.limits + 1e-6)
    save_planner(tmp_path / "p.pt", network, {"note": 1})
    loaded, provenance = load_planner(tmp_path / "p.pt")
    assert provenance == {"note": 1}
    x = torch.randn(3, 724)
    torch.testing.assert_close(loaded(x), network(x))


def test_wrong_architecture_is_a_clear_error(tmp_path):
    save_planner(tmp_path / "p.pt", PlannerNetwork(PlannerConfig(hidden=(64, 64))), {})
    payload = torch.load(tmp_path / "p.pt", weights_only=False)
    payload["config"]["hidden"] = [256, 256]
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(PlannerFileError, match="architecture"):
        load_planner(tmp_path / "bad.pt")
    torch.save({"format": "lflh-hallucinator-v1"}, tmp_path / "h.pt")
    with pytest.raises(PlannerFileError, match="not an lflh planner"):
        load_planner(tmp_path / "h.pt")
