"""The plant refuses what is not a torque or a step count, naming the value, and steps nothing then."""

from __future__ import annotations

import re

import numpy as np
import pytest

from formulations.errors import ParameterError, ShapeError
from sim.plant import Plant
from tests.scenes import planar_two_link_on_wall, wall_q

A_WALL = 1.2


@pytest.fixture
def plant() -> Plant:
    return Plant(planar_two_link_on_wall(A_WALL), 1e-3, q0=wall_q(A_WALL, 0.6))


@pytest.mark.parametrize("steps", ["x", -1, 2.5, None, True, np.float64(3.0)])
def test_run_needs_a_non_negative_integer_count(plant, steps):
    with pytest.raises(ParameterError, match=re.escape(f"steps must be a non-negative integer, got {steps!r}")):
        plant.run(np.zeros(2), steps)
    assert plant.t == 0.0


def test_run_checks_the_torque_before_any_step(plant):
    with pytest.raises(ShapeError, match=r"tau must have shape \(2,\)"):
        plant.run(np.zeros(3), 5)
    assert plant.t == 0.0
    state = plant.run(np.zeros(2), np.int64(3))
    assert plant.t == pytest.approx(3e-3) and state.t == plant.t
    assert plant.run(np.zeros(2), 0).t == plant.t


@pytest.mark.parametrize(
    ("tau", "kind"), [(["1.0", "2.0"], "strings"), (np.array([1 + 2j, 0]), "complex numbers"), ([None, 0.0], "objects")]
)
def test_tau_must_be_real_numbers(plant, tau, kind):
    with pytest.raises(ShapeError, match=rf"tau must be a real numeric vector of shape \(2,\), got {kind}"):
        plant.step(tau)
    with pytest.raises(ShapeError, match="tau must be a real numeric"):
        plant.forward_dynamics(plant.state.q, plant.state.v, tau)
    assert plant.t == 0.0
