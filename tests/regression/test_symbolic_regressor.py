"""gprl.SymbolicRegressor: the GP engine with a regression-error fitness, as a scikit-learn estimator."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone
from sklearn.utils.estimator_checks import check_estimator

import gprl
from gprl.gp.complexity import text_complexity
from gprl.regression.fitness import RegressionError
from gprl.gp import default_primitive_set
from gprl.gp.individual import tree_from_prefix_string

SMALL = dict(population_size=60, n_generations=8, seed=2)


@pytest.fixture(scope="module")
def linear_law():
    X = np.random.default_rng(0).uniform(-2, 2, size=(500, 3))
    return X, 2.0 * X[:, 0] - X[:, 1]


@pytest.fixture(scope="module")
def fitted(linear_law):
    X, y = linear_law
    return gprl.SymbolicRegressor(population_size=200, n_generations=20, seed=1).fit(X, y)


def test_it_finds_a_linear_law_and_its_front_improves_with_complexity(fitted, linear_law):
    X, y = linear_law
    front = fitted.pareto_front_
    assert front["error"].min() < 1e-5
    assert front["complexity"].is_monotonic_increasing and front["error"].is_monotonic_decreasing
    assert front.loc[front["error"].idxmin(), "complexity"] <= 7  # 2*x0 - x1
    np.testing.assert_allclose(fitted.predict(X), y, atol=1e-4)
    assert fitted.score(X, y) > 0.999999


def test_every_entry_lists_the_complexity_and_error_of_the_equation_it_prints(fitted, linear_law):
    X, y = linear_law
    for row in fitted.pareto_front_.itertuples():
        assert text_complexity([row.expression], fitted.feature_names_) == row.complexity
        rmse = np.sqrt(np.mean((fitted.predict(X, complexity=row.complexity) - y) ** 2))
        assert rmse == pytest.approx(row.error, rel=1e-4, abs=1e-6)
    with pytest.raises(ValueError, match="no entry of complexity 2.5"):
        fitted.predict(X, complexity=2.5)
    assert {symbol.name for symbol in fitted.sympy().free_symbols} == {"x0", "x1"}  # 2*x0 - x1
    assert "x_{0}" in fitted.latex()


def test_dataframe_columns_name_the_variables_where_they_are_valid_names(linear_law):
    X, y = linear_law
    named = gprl.SymbolicRegressor(**SMALL).fit(pd.DataFrame(X, columns=["theta", "omega", "x"]), y)
    assert named.feature_names_ == ("theta", "omega", "x")
    assert any("theta" in text for text in named.pareto_front_["expression"])
    unnamed = gprl.SymbolicRegressor(**SMALL).fit(pd.DataFrame(X, columns=["a b", "tanh", "c"]), y)
    assert unnamed.feature_names_ == ("x0", "x1", "x2")


def test_a_copy_that_cannot_beat_its_original_is_pruned_and_the_others_are_exact():
    """Pruning stops a local-search copy once the rows summed so far prove its error ends at or
    above its original's; the errors of the other trees are those of an unpruned evaluation."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(5000, 2))
    y = np.tanh(X[:, 0]) + 0.5 * X[:, 1]
    primitive_set = default_primitive_set(("x0", "x1"))
    texts = ["x0", "add(tanh(x0), mul(0.5, x1))", "mul(100.0, x1)", "add(tanh(x0), mul(0.49, x1))"]
    trees = [tree_from_prefix_string(text, primitive_set) for text in texts]
    fitness = RegressionError(X, y, primitive_set, chunk_rows=256)
    exact, none_pruned = fitness.errors(trees)
    assert not none_pruned.any()
    # must end below: none, none, the original's error (far worse: pruned), a near-tie (not)
    bound = np.array([np.inf, np.inf, exact[0], exact[3] * 1.0001])
    errors, pruned = fitness.errors(trees, must_end_below=bound)
    assert pruned.tolist() == [False, False, True, False]
    assert errors[~pruned].tolist() == exact[~pruned].tolist()  # bit for bit
    assert exact[2] >= bound[2] and errors[2] < exact[2]  # stopped early, on a partial sum


def test_errors_follow_the_metric_and_the_output_bounds():
    primitive_set = default_primitive_set(("x0",))
    X = np.array([[0.0], [1.0], [3.0]])
    y = np.array([0.0, 1.0, 1.0])
    tree = tree_from_prefix_string("x0", primitive_set)
    assert RegressionError(X, y, primitive_set).errors([tree])[0][0] == pytest.approx(np.sqrt(4 / 3))
    assert RegressionError(X, y, primitive_set, metric="mae").errors([tree])[0][0] == pytest.approx(2 / 3)
    assert RegressionError(X, y, primitive_set, output_bounds=(-1.0, 1.0)).errors([tree])[0][0] == 0.0
    broken = tree_from_prefix_string("div(x0, 0.0)", primitive_set)  # protected: finite
    assert np.isfinite(RegressionError(X, y, primitive_set).errors([broken])[0][0])
    with pytest.raises(ValueError, match="metric must be one of rmse, mse, mae"):
        RegressionError(X, y, primitive_set, metric="r2")


def test_it_is_a_scikit_learn_estimator():
    estimator = gprl.SymbolicRegressor(population_size=16, n_generations=2, max_depth=3)
    assert clone(estimator).get_params() == estimator.get_params()
    assert estimator.set_params(metric="mae").metric == "mae"
    check_estimator(estimator.set_params(metric="rmse"))


def test_a_stopped_fit_resumes_from_its_checkpoint_to_the_uninterrupted_front(linear_law, tmp_path):
    X, y = linear_law
    uninterrupted = gprl.SymbolicRegressor(**SMALL).fit(X, y)
    checkpoint = str(tmp_path / "sr.json")
    stopped = {**SMALL, "n_generations": 3, "checkpoint_path": checkpoint, "checkpoint_every": 2}
    gprl.SymbolicRegressor(**stopped).fit(X, y)
    resumed = gprl.SymbolicRegressor(**{**stopped, "n_generations": 8, "resume": True}).fit(X, y)
    pd.testing.assert_frame_equal(resumed.pareto_front_, uninterrupted.pareto_front_)
    assert resumed.history_["generation"].tolist() == list(range(9))
    # without resume=True the checkpoint is written over by a fresh search
    assert len(gprl.SymbolicRegressor(**stopped).fit(X, y).history_) == 4


def test_a_checkpoint_resumes_only_on_the_data_and_settings_it_was_written_with(linear_law, tmp_path):
    X, y = linear_law
    settings = {**SMALL, "n_generations": 2, "checkpoint_path": str(tmp_path / "sr.json"), "resume": True}
    gprl.SymbolicRegressor(**settings).fit(X, y)
    with pytest.raises(ValueError, match=r"is of a regression on other data: its hall of fame scores up to"):
        gprl.SymbolicRegressor(**settings).fit(X, y + 1.0)
    with pytest.raises(ValueError, match=r"is of a search with regression\.metric=rmse, not mae"):
        gprl.SymbolicRegressor(**settings, metric="mae").fit(X, y)


def test_a_checkpoint_resumes_on_its_data_as_another_cpu_rounds_them(linear_law, tmp_path, caplog):
    """D̂ computed again on another CPU differs in the last bits; the search goes on, and its
    next checkpoint records the new data's digest."""
    import json

    X, y = linear_law
    path = tmp_path / "sr.json"
    settings = {**SMALL, "n_generations": 2, "checkpoint_path": str(path), "resume": True}
    gprl.SymbolicRegressor(**settings).fit(X, y)
    written = json.loads(path.read_text())["search_parameters"]["regression"]["data_sha256"]
    rounded = y * (1.0 + 1e-12 * np.sign(np.sin(np.arange(len(y)))))

    with caplog.at_level("WARNING", logger="gprl.regression.data_change"):
        gprl.SymbolicRegressor(**{**settings, "n_generations": 3}).fit(X, rounded)

    assert "scores the same on them within" in caplog.text
    state = json.loads(path.read_text())
    assert state["generation"] == 3
    assert state["search_parameters"]["regression"]["data_sha256"] not in (None, written)
