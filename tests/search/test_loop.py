"""The generation loop: the population shares, and every role called through its protocol."""

from __future__ import annotations

import gprl
from gprl.search.loop import operator_counts


def test_operator_counts_follow_the_paper_ratios():
    assert operator_counts(1000, gprl.GPRL().rates()) == {
        "crossover": 450, "reproduction": 50, "cancellation": 100, "mutation": 100, "new_random": 300,
    }


def test_operator_counts_fill_small_populations_exactly():
    for size in range(1, 40):
        counts = operator_counts(size, gprl.GPRL().rates())
        assert sum(counts.values()) == size and counts["crossover"] % 2 == 0 and min(counts.values()) >= 0


class _Seeded:
    """An initialiser that hands out the given prefix-string trees in turn (one tree each)."""

    def __init__(self, texts: list[str]) -> None:
        self.texts, self.calls = texts, 0

    def __call__(self, primitive_set, rng, n_trees):
        from gprl.gp.individual import PolicyIndividual, tree_from_prefix_string

        text = self.texts[self.calls % len(self.texts)]
        self.calls += 1
        return PolicyIndividual([tree_from_prefix_string(text, primitive_set)])


def test_cancelled_policies_enter_the_front_at_their_own_complexity():
    data = gprl.collect_transitions("mountain-car", 500, seed=0, progress=False)
    model = gprl.TrueDynamicsModel("mountain-car")
    seeded = _Seeded(["add(rho_dot, sub(rho, rho))", "mul(rho_dot, div(rho, rho))"])
    search = gprl.GPRL(
        population_size=10, n_generations=1, n_start_states=20, horizon=50, seed=0,
        crossover_rate=0.0, reproduction_rate=0.0, mutation_rate=0.0, new_random_rate=0.0, cancellation_rate=1.0,
        operators={"init": seeded}, progress=False,
    ).fit(model, data)
    assert [(entry.complexity, entry.expression) for entry in search.pareto_front_] == [(1, "rho_dot")]


def test_every_front_entry_lists_the_complexity_of_the_expression_it_prints():
    from gprl.gp.complexity import text_complexity

    data = gprl.collect_transitions("cart-pole", 1000, seed=0, progress=False)
    model = gprl.TrueDynamicsModel("cart-pole")
    search = gprl.GPRL(population_size=60, n_generations=4, n_start_states=30, start_states="data", seed=1,
                       progress=False).fit(model, data)
    front = search.pareto_front_
    assert len(front) >= 2
    for entry in front:
        policy = entry.policy
        assert entry.complexity == text_complexity(policy.expression_strings, policy.variable_names,
                                                   front.complexity_weights), entry.expression
    returns = [entry.model_return for entry in front]
    assert returns == sorted(returns) and len(set(returns)) == len(returns)  # each beats every simpler one
