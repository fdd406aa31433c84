"""The generation loop: the population shares, and every role called through its protocol."""

from __future__ import annotations

import pytest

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


@pytest.mark.parametrize("text", ["add(rho_dot, sub(rho, rho))", "mul(rho_dot, div(rho, rho))"])
def test_each_cancellation_case_alone_gives_a_complexity_one_entry(text):
    data = gprl.collect_transitions("mountain-car", 500, seed=0, progress=False)
    search = gprl.GPRL(
        population_size=10, n_generations=1, n_start_states=20, horizon=50, seed=0,
        crossover_rate=0.0, reproduction_rate=0.0, mutation_rate=0.0, new_random_rate=0.0, cancellation_rate=1.0,
        operators={"init": _Seeded([text])}, progress=False,
    ).fit(gprl.TrueDynamicsModel("mountain-car"), data)
    assert [(entry.complexity, entry.expression) for entry in search.pareto_front_] == [(1, "rho_dot")]


def test_mutation_copies_default_to_the_cancellation_share_of_the_population():
    assert gprl.GPRL(population_size=100).mutation_copies() == 10  # MC, Table 2
    assert gprl.GPRL(population_size=1000).mutation_copies() == 100  # CPB and IB
    assert gprl.GPRL(population_size=1000, n_mutation_copies=5).mutation_copies() == 5


def _population_best(local_search: str, generations: int = 6) -> list[float]:
    from gprl.gp.individual import fitness_value
    from gprl.search.loop import SearchRun

    data = gprl.collect_transitions("mountain-car", 500, seed=0, progress=False)
    search = gprl.GPRL(population_size=30, n_start_states=20, horizon=60, seed=3, local_search=local_search,
                       progress=False)
    search._validate()
    run = SearchRun(search, gprl.TrueDynamicsModel("mountain-car"), data, None)
    run.initialise()
    best = [max(map(fitness_value, run.population))]
    for _ in range(generations):
        run.next_generation()
        best.append(max(map(fitness_value, run.population)))
    return best


def test_the_papers_local_search_keeps_the_best_individual_every_generation():
    best = _population_best("best")
    assert all(later >= earlier for earlier, later in zip(best, best[1:])), best


def test_tournament_local_search_stays_selectable():
    search = gprl.GPRL(local_search="tournament", n_mutation_copies=5)
    assert search.get_params()["local_search"] == "tournament"
    with pytest.raises(ValueError, match="local_search must be one of 'best', 'tournament'"):
        gprl.GPRL(local_search="elite").fit(gprl.TrueDynamicsModel("mountain-car"),
                                            gprl.collect_transitions("mountain-car", 100, seed=0, progress=False))
