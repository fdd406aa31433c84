"""Model returns of whole populations: same numbers as plain rollouts, robust to NaN, cached."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from deap import gp

from gprl.envs.cart_pole import CartPolePhysics
from gprl.envs.mountain_car import MountainCarPhysics
from gprl.search.fitness import INVALID_FITNESS, ModelReturn
from gprl.search.cache import FitnessCache
from gprl.gp.primitive import Constant
from gprl.gp.primitive_set import default_primitive_set
from gprl.models.base import StepResult


class PhysicsModel:
    """Test double of ``TrueDynamicsModel``: the exact physics as a world model (any dtype)."""

    history = 0
    device = torch.device("cpu")

    def __init__(self, physics) -> None:
        self.physics = physics
        self.state_names = physics.state_names
        self.action_names = physics.action_names
        self.action_low = physics.action_low
        self.action_high = physics.action_high

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        return StepResult(*self.physics.step(states, actions))


class WindowModel:
    """A history model double: windows of 3 observations (x, y), two actions, no terminals."""

    history = 3
    device = torch.device("cpu")
    state_names = ("x", "y")
    action_names = ("push_x", "push_y")
    action_low = (-1.0, -0.5)
    action_high = (1.0, 0.5)

    @staticmethod
    def advance(windows, actions):
        """One step on numpy or torch windows: the newest observation moves, the oldest drops."""
        newest = windows[:, 0] + 0.1 * actions + 0.05 * windows[:, 2]
        reward = -(newest**2).sum(1)
        return newest, reward

    def step(self, windows: torch.Tensor, actions: torch.Tensor) -> StepResult:
        newest, reward = self.advance(windows, actions)
        shifted = torch.cat([newest.unsqueeze(1), windows[:, :-1]], dim=1)
        return StepResult(shifted, reward, torch.zeros(len(windows), dtype=torch.bool))


class InfiniteRewardModel(PhysicsModel):
    """Returns an infinite reward wherever the action exceeds 0.5."""

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        next_states, rewards, terminals = self.physics.step(states, actions)
        return StepResult(next_states, torch.where(actions[:, 0] > 0.5, torch.inf, rewards), terminals)


def tree_of(text: str, primitive_set):
    """Parse a prefix expression; numbers become the contract's ``z`` constants."""
    parsed = gp.PrimitiveTree.from_string(text, primitive_set.pset)
    return gp.PrimitiveTree(
        [Constant(node.value) if node.arity == 0 and isinstance(node.value, float) else node for node in parsed]
    )


@pytest.fixture(scope="module")
def mountain_car():
    physics = MountainCarPhysics()
    return physics, default_primitive_set(physics.state_names)


@pytest.fixture(scope="module")
def cart_pole():
    physics = CartPolePhysics()
    return physics, default_primitive_set(physics.state_names)


def numpy_rollout(physics, policy, starts: np.ndarray, horizon: int, gamma: float) -> np.ndarray:
    """Discounted return of ``policy`` from each start, by stepping the numpy physics directly."""
    states, total = starts.copy(), np.zeros(len(starts))
    for step in range(horizon):
        states, rewards, _ = physics.step(states, policy(states))
        total += gamma**step * rewards
    return total


def test_bang_bang_on_mountain_car_matches_a_direct_physics_rollout(mountain_car):
    physics, primitive_set = mountain_car
    starts = np.stack([np.linspace(-1.2, 0.6, 400), np.zeros(400)], axis=1)
    bang_bang = tree_of("if_then_else(lt(rho_dot, 0.0), -1.0, 1.0)", primitive_set)
    fitness = ModelReturn(
        PhysicsModel(physics), starts, primitive_set=primitive_set, horizon=200, gamma=0.985, dtype=torch.float64
    )([[bang_bang]])
    expected = numpy_rollout(physics, lambda s: np.where(s[:, 1:] < 0, -1.0, 1.0), starts, 200, 0.985).mean()
    assert fitness[0] == pytest.approx(expected, rel=1e-9)
    assert fitness[0] == pytest.approx(-42.0, abs=0.4)  # benchmarks.md §1.6 and §5: 41.7-42.2, kappa = 1


def cart_pole_starts(physics, n: int) -> np.ndarray:
    """Half benchmark starts, half already failed: the mix the "data" protocol produces."""
    rng = np.random.default_rng(0)
    starts = physics.sample_initial(rng, n)
    starts[: n // 2, 0] = rng.choice([-1.0, 1.0], n // 2) * rng.uniform(0.71, 1.0, n // 2)
    return starts


def test_compaction_gives_the_same_fitness_as_stepping_every_row(cart_pole):
    physics, primitive_set = cart_pole
    rng = np.random.default_rng(1)
    texts = ["mul(10.0, theta)", "add(mul(3.0, theta), mul(0.5, theta_dot))", "0.0", "tanh(rho_dot)"]
    population = [[tree_of(text, primitive_set)] for text in texts]
    population += [[tree_of(f"mul({value}, add(theta, mul(0.2, rho)))", primitive_set)] for value in rng.uniform(0, 20, 16)]
    starts = cart_pole_starts(physics, 40)
    arguments = dict(
        primitive_set=primitive_set, horizon=100, gamma=0.97, dtype=torch.float64, cache=False,
        skip_absorbed_starts=False,  # the failed starts go through the rollout, too
    )
    compact = ModelReturn(PhysicsModel(physics), starts, compact=True, **arguments)
    full = ModelReturn(PhysicsModel(physics), starts, compact=False, **arguments)
    np.testing.assert_allclose(compact(population), full(population), rtol=1e-12)
    assert compact.stats.n_rows_stepped < full.stats.n_rows_stepped / 2


def test_population_fitness_equals_one_policy_at_a_time(cart_pole):
    physics, primitive_set = cart_pole
    starts = cart_pole_starts(physics, 30)
    population = [[tree_of(f"mul({gain}, add(theta, theta_dot))", primitive_set)] for gain in (0.5, 2.0, 8.0, 30.0)]
    evaluate = ModelReturn(PhysicsModel(physics), starts, primitive_set=primitive_set, horizon=40, gamma=0.97, cache=False)
    together = evaluate(population)
    alone = np.concatenate([evaluate([individual]) for individual in population])
    np.testing.assert_allclose(together, alone, rtol=1e-6)
    assert len(set(np.round(together, 4))) == 4  # the four gains really differ


def test_skipping_absorbed_start_states_changes_no_fitness(cart_pole):
    physics, primitive_set = cart_pole
    population = [[tree_of(f"mul({gain}, add(theta, theta_dot))", primitive_set)] for gain in (0.5, 8.0, 30.0)]
    starts = cart_pole_starts(physics, 30)
    arguments = dict(primitive_set=primitive_set, horizon=40, gamma=0.97, dtype=torch.float64)
    skipping = ModelReturn(PhysicsModel(physics), starts, **arguments)
    stepping = ModelReturn(PhysicsModel(physics), starts, skip_absorbed_starts=False, **arguments)
    np.testing.assert_allclose(skipping(population), stepping(population), rtol=1e-12)
    assert skipping.n_absorbed_starts == 15
    assert skipping.stats.n_rows_stepped < stepping.stats.n_rows_stepped


def test_failed_start_states_score_the_absorbing_reward(cart_pole):
    physics, primitive_set = cart_pole
    failed = np.array([[0.9, 0.0, 0.0, 0.0], [0.0, 0.0, 3.0, 0.0]])
    fitness = ModelReturn(PhysicsModel(physics), failed, primitive_set=primitive_set, horizon=100, gamma=0.97)(
        [[tree_of("theta", primitive_set)]]
    )
    assert fitness[0] == pytest.approx(-(1 - 0.97**100) / (1 - 0.97), rel=1e-6)  # -31.75, the worst return


def test_nan_and_infinite_actions_get_the_invalid_fitness_and_are_counted(cart_pole):
    physics, primitive_set = cart_pole
    population = [
        [gp.PrimitiveTree([primitive_set.pset.mapping["add"], primitive_set.pset.mapping["theta"], Constant(np.nan)])],
        [tree_of("mul(mul(1e30, 1e30), theta_dot)", primitive_set)],  # inf in float32
        [tree_of("mul(10.0, theta)", primitive_set)],
    ]
    evaluate = ModelReturn(
        PhysicsModel(physics), physics.sample_initial(np.random.default_rng(0), 20),
        primitive_set=primitive_set, horizon=100, gamma=0.97,
    )
    fitness = evaluate(population)
    assert fitness[:2].tolist() == [INVALID_FITNESS, INVALID_FITNESS]
    assert -31.75 < fitness[2] <= 0
    assert evaluate.n_nonfinite == 2


def test_a_model_returning_infinity_marks_only_that_policy_invalid(cart_pole):
    physics, primitive_set = cart_pole
    evaluate = ModelReturn(
        InfiniteRewardModel(physics), physics.sample_initial(np.random.default_rng(0), 10),
        primitive_set=primitive_set, horizon=20, gamma=0.97, invalid_fitness=-1e6,
    )
    fitness = evaluate([[tree_of("0.9", primitive_set)], [tree_of("0.1", primitive_set)]])
    assert fitness[0] == -1e6
    assert np.isfinite(fitness[1]) and fitness[1] > -1e6
    assert evaluate.n_nonfinite == 1


def test_duplicate_individuals_are_evaluated_once_and_then_hit_the_cache(cart_pole):
    physics, primitive_set = cart_pole
    evaluate = ModelReturn(
        PhysicsModel(physics), physics.sample_initial(np.random.default_rng(0), 10),
        primitive_set=primitive_set, horizon=30, gamma=0.97,
    )
    first, second = [tree_of("mul(10.0, theta)", primitive_set)], [tree_of("theta_dot", primitive_set)]
    fitness = evaluate([first, first, second])
    assert fitness[0] == fitness[1]
    assert (evaluate.stats.n_evaluations, evaluate.stats.n_duplicates) == (2, 1)
    again = evaluate([[tree_of("mul(10.0, theta)", primitive_set)], second])
    assert again.tolist() == [fitness[0], fitness[2]]
    assert evaluate.stats.n_evaluations == 2 and evaluate.stats.n_cache_hits == 2


def test_multi_tree_individuals_on_a_history_model_match_a_direct_rollout():
    model = WindowModel()
    names = ("x_0", "y_0", "x_1", "y_2")
    primitive_set = default_primitive_set(names)
    mean, std = np.array([0.5, -0.5]), np.array([2.0, 4.0])
    windows = np.random.default_rng(0).normal(size=(25, 3, 2))
    population = [
        [tree_of("sub(x_0, y_2)", primitive_set), tree_of("mul(x_1, 3.0)", primitive_set)],
        [tree_of("tanh(y_0)", primitive_set), tree_of("if_then_else(gt(x_0, y_0), 1.0, -1.0)", primitive_set)],
    ]
    fitness = ModelReturn(
        model, windows, primitive_set=primitive_set, horizon=15, gamma=0.9,
        normalization=(mean, std), dtype=torch.float64,
    )(population)

    def policy(index: int, window: np.ndarray) -> np.ndarray:
        z = (window - mean) / std
        x0, y0, x1, y2 = z[:, 0, 0], z[:, 0, 1], z[:, 1, 0], z[:, 2, 1]
        if index == 0:
            actions = np.stack([x0 - y2, x1 * 3.0], axis=1)
        else:
            actions = np.stack([np.tanh(y0), np.where(x0 > y0, 1.0, -1.0)], axis=1)
        return np.clip(actions, model.action_low, model.action_high)

    for index in range(2):
        state, total = windows.copy(), np.zeros(len(windows))
        for step in range(15):
            newest, reward = model.advance(state, policy(index, state))
            state = np.concatenate([newest[:, None], state[:, :-1]], axis=1)
            total += 0.9**step * reward
        assert fitness[index] == pytest.approx(total.mean(), rel=1e-9)


def test_per_step_and_quality_set_the_scale_and_the_discount(cart_pole):
    physics, primitive_set = cart_pole
    failed = np.array([[0.9, 0.0, 0.0, 0.0]])
    arguments = dict(primitive_set=primitive_set, horizon=100)
    policy = [[tree_of("theta", primitive_set)]]
    per_step = ModelReturn(PhysicsModel(physics), failed, gamma=1.0, per_step=True, **arguments)(policy)
    assert per_step[0] == pytest.approx(-1.0)
    with_quality = ModelReturn(PhysicsModel(physics), failed, quality=0.5, **arguments)
    assert with_quality.gamma ** 99 == pytest.approx(0.5)


def test_wrong_number_of_trees_is_rejected(cart_pole):
    physics, primitive_set = cart_pole
    evaluate = ModelReturn(PhysicsModel(physics), np.zeros((1, 4)), primitive_set=primitive_set, horizon=5, gamma=0.97)
    tree = tree_of("theta", primitive_set)
    with pytest.raises(ValueError, match=re.escape("individual 0 has 2 trees but the model has 1 actions (force)")):
        evaluate([[tree, tree]])


def test_gamma_and_quality_are_exclusive(cart_pole):
    physics, primitive_set = cart_pole
    with pytest.raises(ValueError, match="give exactly one of gamma and quality"):
        ModelReturn(PhysicsModel(physics), np.zeros((1, 4)), primitive_set=primitive_set, horizon=5, gamma=0.9, quality=0.5)


def test_fitness_cache_evicts_the_least_recently_used_and_round_trips():
    cache = FitnessCache(max_size=2)
    cache.put("a", 1.0)
    cache.put("b", 2.0)
    assert cache.get("a") == 1.0  # "b" is now the oldest
    cache.put("c", 3.0)
    assert "b" not in cache and cache.get("b") is None
    restored = FitnessCache.from_state_dict(cache.state_dict())
    assert (restored.get("a"), restored.get("c"), restored.hits, restored.misses) == (1.0, 3.0, 3, 1)


class BufferedModel(PhysicsModel):
    """Writes into a scratch buffer it allocates on first use, like the fused MLP kernel."""

    buffer = None

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        if self.buffer is None or self.buffer.shape != states.shape:
            self.buffer = torch.empty_like(states)
        self.buffer.copy_(states)
        return super().step(self.buffer, actions)


def test_the_model_stays_usable_outside_the_rollout(cart_pole):
    physics, primitive_set = cart_pole
    model = BufferedModel(physics)
    starts = physics.sample_initial(np.random.default_rng(0), 4)
    ModelReturn(model, starts, primitive_set=primitive_set, horizon=3, gamma=0.97)([[tree_of("theta", primitive_set)]])
    model.step(torch.as_tensor(starts, dtype=torch.float32), torch.zeros(4, 1))  # no inference-tensor error


class CountingModel:
    """x' = x + 1, reward x', terminal once x' >= 2, and it never freezes (like a learned model)."""

    history = 0
    device = torch.device("cpu")
    state_names = ("x",)
    action_names = ("a",)
    action_low = (-1.0,)
    action_high = (1.0,)

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        next_states = states + 1.0
        return StepResult(next_states, next_states[:, 0], next_states[:, 0] >= 2)


def test_compaction_makes_terminal_states_absorbing_for_models_that_do_not_freeze():
    primitive_set = default_primitive_set(("x",))
    fitness = ModelReturn(CountingModel(), np.zeros((1, 1)), primitive_set=primitive_set, horizon=5, gamma=1.0)(
        [[tree_of("x", primitive_set)]]
    )
    assert fitness[0] == 1 + 2 * 4  # rewards 1, then 2 on reaching x = 2 and for every later step


def test_a_policy_input_the_model_lacks_is_reported(cart_pole):
    physics, _ = cart_pole
    with pytest.raises(ValueError, match=re.escape("policy input 'speed' is not a model state (theta, theta_dot, rho, rho_dot)")):
        ModelReturn(
            PhysicsModel(physics), np.zeros((1, 4)), primitive_set=default_primitive_set(("speed",)), horizon=5, gamma=0.9
        )


def test_proposals_that_cannot_beat_their_target_are_pruned_and_the_rest_are_exact(cart_pole):
    physics, primitive_set = cart_pole
    starts = cart_pole_starts(physics, 60)
    gains = np.random.default_rng(4).normal(1.0, 0.4, 40)
    population = [[tree_of(f"mul({gain * 8.0}, add(theta, mul({gain * 0.3}, theta_dot)))", primitive_set)]
                  for gain in gains]
    arguments = dict(primitive_set=primitive_set, horizon=100, gamma=0.97, cache=False)
    exact = ModelReturn(PhysicsModel(physics), starts, **arguments)
    values = exact(population)
    target = float(np.median(values))
    bounded = ModelReturn(PhysicsModel(physics), starts, **arguments)
    answered = bounded(population, must_beat=np.full(len(population), target))
    pruned = np.isnan(answered)
    assert 0 < pruned.sum() and bounded.stats.n_pruned == pruned.sum()
    assert (values[pruned] <= target).all()  # only proposals that could not beat the target
    assert (values[values > target] == answered[values > target]).all()  # exactly, not approximately
    np.testing.assert_array_equal(answered[~pruned], values[~pruned])
    assert bounded.stats.n_rows_stepped < exact.stats.n_rows_stepped


def test_nothing_is_pruned_without_a_reward_bound(cart_pole):
    physics, primitive_set = cart_pole

    class Unbounded(PhysicsModel):  # a task layer that does not say how large a reward can be
        def __init__(self, physics):
            super().__init__(physics)
            self.physics = type("Task", (), {"terminal": physics.terminal, "reward": physics.reward})()
            self._physics = physics

        def step(self, states, actions):
            return StepResult(*self._physics.step(states, actions))

    starts = cart_pole_starts(physics, 20)
    population = [[tree_of("mul(0.1, theta)", primitive_set)]]
    evaluate = ModelReturn(Unbounded(physics), starts, primitive_set=primitive_set, horizon=50, gamma=0.97)
    assert evaluate.max_reward is None
    assert np.isfinite(evaluate(population, must_beat=[0.0])).all()


class PartlyInfiniteModel(PhysicsModel):
    """The physics, except that a state with the cart right of 1.5 steps to infinity."""

    def step(self, states: torch.Tensor, actions: torch.Tensor) -> StepResult:
        next_states, rewards, terminals = self.physics.step(states, actions)
        broken = next_states[:, 2] > 1.5
        next_states = torch.where(broken.unsqueeze(1), torch.full_like(next_states, np.inf), next_states)
        return StepResult(next_states, rewards, terminals)


@pytest.mark.parametrize("model_class", [PhysicsModel, PartlyInfiniteModel])
def test_compiled_bookkeeping_gives_the_torch_operations_results_bit_for_bit(cart_pole, model_class, monkeypatch):
    from gprl.search import rollout, step_kernels

    if not step_kernels.available():
        pytest.skip("the step kernels need numba")
    physics, primitive_set = cart_pole
    rng = np.random.default_rng(6)
    population = [[tree_of(f"mul({gain}, add(theta, mul({rate}, theta_dot)))", primitive_set)]
                  for gain, rate in zip(rng.uniform(-5, 15, 30), rng.uniform(0, 1, 30))]
    population += [[tree_of("mul(mul(1e30, 1e30), theta_dot)", primitive_set)], [tree_of("rho_dot", primitive_set)]]
    starts = cart_pole_starts(physics, 50)
    arguments = dict(primitive_set=primitive_set, horizon=100, gamma=0.97, cache=False, dtype=torch.float32)
    must_beat = np.where(np.arange(len(population)) % 3 == 0, -20.0, -np.inf)  # some are pruned
    compiled = ModelReturn(model_class(physics), starts, **arguments)
    expected_compiled = compiled(population, must_beat=must_beat)
    monkeypatch.setattr(rollout.step_kernels, "available", lambda: False)
    reference = ModelReturn(model_class(physics), starts, **arguments)
    expected = reference(population, must_beat=must_beat)
    np.testing.assert_array_equal(expected_compiled, expected)
    assert (compiled.n_nonfinite, compiled.stats.n_pruned) == (reference.n_nonfinite, reference.stats.n_pruned)
    assert compiled.stats.n_rows_stepped == reference.stats.n_rows_stepped
    assert compiled.n_nonfinite >= (2 if model_class is PartlyInfiniteModel else 1)
