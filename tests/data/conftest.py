"""Fixtures of the data tests: paper-sized data sets, collected once per session."""

from __future__ import annotations

import pytest

from gprl.data import Transitions, collect_transitions
from gprl.envs.cart_pole import CartPolePhysics
from gprl.envs.mountain_car import MountainCarPhysics


@pytest.fixture(scope="session")
def mountain_car_data() -> Transitions:
    return collect_transitions(MountainCarPhysics(), seed=0)


@pytest.fixture(scope="session")
def cart_pole_data() -> Transitions:
    return collect_transitions(CartPolePhysics(), seed=0)
