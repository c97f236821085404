"""Obstacle sets sampled from a trained g_psi, for the synthesis of training data."""

from __future__ import annotations

import numpy as np
import torch

from lflh_drake.hallucination.setups import model_plans
from lflh_drake.hallucination.training import Hallucinator

# Plans per encoder call: bounds the memory of a large plans file.
_CHUNK = 1024


def sample_obstacle_sets(
    hallucinator: Hallucinator,
    plans: np.ndarray,
    samples_per_plan: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Sample ``samples_per_plan`` obstacle sets per plan from g_psi.

    Args:
        hallucinator: from :func:`~lflh_drake.hallucination.training.load_hallucinator`.
        plans: the recorded plans as the plans file holds them, of the hallucinator's
            robot: (n, 500, 9) position, velocity, acceleration for the quadrotor
            (subsampled here to the model's 125 points), (n, 125, 5) for the Jackal.
        samples_per_plan: S >= 1 independent sets per plan.
        rng: the only source of randomness (one torch seed is drawn from it), so equal
            generator states give equal sets.

    Returns:
        (centers, semi_axes), each (n, S, K, D) float64 (m), in each plan's own frame (the
        frame of its first pose, as in the plans file): K axis-aligned ellipsoids (15 in 3D)
        or ellipses (10 in 2D) with semi-axes > 0 along the frame's axes. Sets are not
        filtered: a caller that needs the clearance c (``hallucinator.encoder.config
        .clearance``) between a set and its plan drops the sets that break it.

    Raises:
        ConfigurationMismatchError (a ValueError): plans of the other robot or shape.
    """
    if int(samples_per_plan) != samples_per_plan or samples_per_plan < 1:
        raise ValueError(f"samples_per_plan must be an integer >= 1, got {samples_per_plan}")
    config = hallucinator.encoder.config
    inputs = torch.as_tensor(model_plans(plans, config), dtype=torch.float64)
    generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
    shape = (inputs.shape[0], int(samples_per_plan), config.num_obstacles, config.dim)
    centers, semi_axes = np.zeros(shape), np.zeros(shape)
    with torch.no_grad():
        for start in range(0, inputs.shape[0], _CHUNK):
            distribution = hallucinator.encoder(inputs[start : start + _CHUNK])
            for s in range(shape[1]):
                sample_centers, sample_axes = distribution.sample(generator)
                centers[start : start + _CHUNK, s] = sample_centers.numpy()
                semi_axes[start : start + _CHUNK, s] = sample_axes.numpy()
    return centers, semi_axes
