"""The generation loop: reproducibility, checkpoints and resume, stopping rules, validation."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

import gprl
from gprl.search.checkpoint import checksum
from gprl.search.estimator import GPRL
from gprl.exceptions import NotFittedError
from gprl.models.true_dynamics import TrueDynamicsModel

SMALL = dict(population_size=24, n_start_states=16, horizon=40, n_mutation_copies=2)


@pytest.fixture(scope="module")
def mountain_car():
    data = gprl.collect_transitions("gprl/MountainCar-v0", 2000, seed=0)
    return TrueDynamicsModel("gprl/MountainCar-v0"), data


def front_rows(search: GPRL) -> list[tuple]:
    return [(c.complexity, c.model_return, c.expression) for c in search.pareto_front_]


def test_same_seed_gives_the_identical_front(mountain_car):
    model, data = mountain_car
    first = GPRL(n_generations=3, seed=7, **SMALL).fit(model, data)
    second = GPRL(n_generations=3, seed=7, **SMALL).fit(model, data)
    assert front_rows(first) == front_rows(second)
    assert first.history_["best_fitness"].tolist() == second.history_["best_fitness"].tolist()


def test_different_seeds_give_different_searches(mountain_car):
    model, data = mountain_car
    first = GPRL(n_generations=2, seed=1, **SMALL).fit(model, data)
    second = GPRL(n_generations=2, seed=2, **SMALL).fit(model, data)
    assert front_rows(first) != front_rows(second)


def test_best_fitness_never_decreases_and_front_is_non_dominated(mountain_car):
    model, data = mountain_car
    search = GPRL(n_generations=4, seed=3, **SMALL).fit(model, data)
    best = search.history_["best_fitness"].tolist()
    assert best == sorted(best)
    front = search.pareto_front_
    complexities = [c.complexity for c in front]
    returns = [c.model_return for c in front]
    assert complexities == sorted(complexities) and returns == sorted(returns)
    assert len(set(returns)) == len(returns)


def test_killed_and_resumed_run_ends_with_the_uninterrupted_front(mountain_car, tmp_path):
    model, data = mountain_car
    uninterrupted = GPRL(n_generations=6, seed=11, **SMALL).fit(model, data)

    checkpoint = tmp_path / "checkpoint.json"
    # "Kill" after generation 3: a callback stops the run right after the checkpoint of gen 3.
    GPRL(n_generations=6, seed=11, checkpoint_path=checkpoint, checkpoint_every=3,
         callbacks=[lambda record: record.generation == 3], **SMALL).fit(model, data)
    assert json.loads(checkpoint.read_text())["generation"] == 3
    resumed = GPRL(n_generations=6, seed=11, checkpoint_path=checkpoint, checkpoint_every=3,
                   **SMALL).fit(model, data, resume=True)

    assert front_rows(resumed) == front_rows(uninterrupted)
    assert resumed.history_["best_fitness"].tolist() == uninterrupted.history_["best_fitness"].tolist()
    assert resumed.history_["generation"].tolist() == list(range(7))


@pytest.fixture(scope="module")
def stopped_at_generation_3(mountain_car, tmp_path_factory):
    """A 6-generation search stopped after its checkpoint of generation 3 (checkpoint and cache
    file), made once; each test resumes its own copy."""
    model, data = mountain_car
    directory = tmp_path_factory.mktemp("stopped")
    GPRL(n_generations=6, seed=11, checkpoint_path=directory / "checkpoint.json", checkpoint_every=3,
         callbacks=[lambda record: record.generation == 3], **SMALL).fit(model, data)
    return directory


def _copy_of(stopped: Path, tmp_path: Path) -> Path:
    for name in ("checkpoint.json", "checkpoint.cache.json"):
        shutil.copy(stopped / name, tmp_path / name)
    return tmp_path / "checkpoint.json"


@pytest.fixture(scope="module")
def resumed_with_its_cache(mountain_car, stopped_at_generation_3, tmp_path_factory):
    model, data = mountain_car
    checkpoint = _copy_of(stopped_at_generation_3, tmp_path_factory.mktemp("kept"))
    return GPRL(n_generations=6, seed=11, checkpoint_path=checkpoint, **SMALL).fit(model, data, resume=True)


def test_the_cache_lives_beside_the_checkpoint_and_a_resume_without_it_ends_the_same(
        mountain_car, stopped_at_generation_3, tmp_path):
    model, data = mountain_car
    uninterrupted = GPRL(n_generations=6, seed=11, **SMALL).fit(model, data)
    checkpoint = _copy_of(stopped_at_generation_3, tmp_path)
    cache = json.loads((tmp_path / "checkpoint.cache.json").read_text())
    assert json.loads(checkpoint.read_text())["fitness_cache"]["entries"] == []
    assert cache["generation"] == 3 and len(cache["entries"]) > SMALL["population_size"]

    (tmp_path / "checkpoint.cache.json").unlink()  # a fresh clone: the checkpoint was committed, its cache not
    resumed = GPRL(n_generations=6, seed=11, checkpoint_path=checkpoint, **SMALL).fit(model, data, resume=True)
    assert front_rows(resumed) == front_rows(uninterrupted)
    assert resumed.history_["best_fitness"].tolist() == uninterrupted.history_["best_fitness"].tolist()
    # the policies the cache held were rolled out again
    assert resumed.fitness_stats_.n_evaluations > uninterrupted.fitness_stats_.n_evaluations


@pytest.mark.parametrize("spoil, reason", [
    (lambda state: state.__setitem__("generation", 6), "is of generation 6, not the checkpoint's 3"),
    (lambda state: state["entries"][0].__setitem__(1, -1.0), "was modified or damaged"),
    (lambda state: state.__setitem__("search_parameters_sha256", "0" * 64), "of a search with other parameters"),
])
def test_a_cache_file_that_does_not_belong_to_the_checkpoint_is_left_out_with_a_warning(
        mountain_car, stopped_at_generation_3, resumed_with_its_cache, tmp_path, spoil, reason):
    model, data = mountain_car
    kept = resumed_with_its_cache
    checkpoint = _copy_of(stopped_at_generation_3, tmp_path)
    cache_file = tmp_path / "checkpoint.cache.json"
    state = json.loads(cache_file.read_text())
    spoil(state)
    if reason != "was modified or damaged":
        state["checksum"] = checksum(state)
    cache_file.write_text(json.dumps(state))
    with pytest.warns(UserWarning, match=re.escape(reason)):
        resumed = GPRL(n_generations=6, seed=11, checkpoint_path=checkpoint, **SMALL).fit(model, data, resume=True)
    assert front_rows(resumed) == front_rows(kept)
    assert resumed.fitness_stats_.n_cache_hits < kept.fitness_stats_.n_cache_hits


def test_resume_without_checkpoint_names_the_missing_file(mountain_car, tmp_path):
    model, data = mountain_car
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        GPRL(checkpoint_path=tmp_path / "none.json", **SMALL).fit(model, data, resume=True)


def test_max_seconds_budgets_each_call_and_the_checkpoint_keeps_the_total(mountain_car, tmp_path):
    model, data = mountain_car
    checkpoint = tmp_path / "checkpoint.json"
    GPRL(n_generations=2, seed=5, checkpoint_path=checkpoint, **SMALL).fit(model, data)
    state = json.loads(checkpoint.read_text())
    state["seconds_elapsed"] = 1e6  # far past the budget below, had it counted the earlier calls
    state["checksum"] = checksum(state)
    checkpoint.write_text(json.dumps(state))
    resumed = GPRL(n_generations=4, seed=5, checkpoint_path=checkpoint, max_seconds=3600,
                   **SMALL).fit(model, data, resume=True)
    assert resumed.history_["generation"].tolist() == list(range(5))
    assert json.loads(checkpoint.read_text())["seconds_elapsed"] > 1e6


def test_stagnation_stops_the_run(mountain_car):
    model, data = mountain_car
    search = GPRL(n_generations=50, stagnation_generations=2, seed=0, **SMALL).fit(model, data)
    assert len(search.history_) < 51


def test_rates_that_do_not_sum_to_one_are_refused(mountain_car):
    model, data = mountain_car
    with pytest.raises(ValueError, match=re.escape("operator rates must be non-negative and sum to 1")):
        GPRL(crossover_rate=0.9, **SMALL).fit(model, data)


def test_unknown_operator_role_is_refused(mountain_car):
    model, data = mountain_car
    with pytest.raises(ValueError, match="unknown operator role"):
        GPRL(operators={"mutaton": "gaussian-constant-mutation"}, **SMALL).fit(model, data)


def test_unfitted_search_names_the_call_to_make():
    with pytest.raises(NotFittedError, match=re.escape("call GPRL(...).fit(model, transitions) first")):
        GPRL().pareto_front_


def test_history_counts_evaluations_and_front_policies_act(mountain_car):
    model, data = mountain_car
    search = GPRL(n_generations=2, seed=5, **SMALL).fit(model, data)
    history = search.history_
    assert {"generation", "best_fitness", "mean_fitness", "n_evaluations", "n_cache_hits", "seconds", "front_size"} <= set(history)
    assert 0 < history["n_evaluations"].iloc[0] <= SMALL["population_size"]  # duplicates run once
    actions = search.pareto_front_.entries[0].policy(data.states[:5])
    assert actions.shape == (5, 1)
