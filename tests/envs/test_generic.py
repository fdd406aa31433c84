"""Tests for gprl/envs/generic.py: the RK4 integrator and the bridge to any gymnasium env."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from gprl.envs import box_action_bounds
from gprl.envs.generic import rk4


def test_rk4_integrates_exponential_growth_to_high_accuracy():
    (value,) = rk4(lambda variables, _: variables, (np.array(1.0),), None, 1.0, 10)
    assert value == pytest.approx(np.e, abs=1e-5)


def test_box_action_bounds_reads_any_continuous_env():
    assert box_action_bounds("Pendulum-v1") == ((-2.0,), (2.0,))
    industrial = gymnasium.make("gprl/IndustrialBenchmark-v0")
    assert box_action_bounds(industrial) == ((-1.0,) * 3, (1.0,) * 3)


def test_box_action_bounds_rejects_discrete_action_spaces():
    with pytest.raises(TypeError, match="needs a continuous Box action space, got Discrete"):
        box_action_bounds(gymnasium.make("CartPole-v1"))
