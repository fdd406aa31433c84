"""Tests for gprl.front and gprl.front_format: the one front type and its front.json codec."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gprl.front import FrontEntry, ParetoFront, load_front
from gprl.front_format import FORMAT
from gprl.policy import Policy

VARIABLES = ["theta", "theta_dot", "rho", "rho_dot"]
FITNESS_INFO = {"source": "model", "horizon": 100, "gamma": 0.97, "start_states": "data",
                "n_start_states": 1000, "per_step": False}

SPEC_EXAMPLE = """{
  "format": "gprl-front/1",
  "benchmark": "gprl/CartPole-v0",
  "variables": ["theta", "theta_dot", "rho", "rho_dot"],
  "actions": ["force"],
  "action_low": [-1.0],
  "action_high": [1.0],
  "history": 0,
  "normalization": null,
  "protected_division_epsilon": 1e-6,
  "complexity_weights": {"variable": 1, "constant": 1, "+": 1, "-": 1, "*": 1, "/": 2,
                         "and": 4, "or": 4, "tanh": 4, "abs": 4, "if": 5, ">": 4, "<": 4},
  "fitness": {"source": "model", "horizon": 100, "gamma": 0.97, "start_states": "data",
              "n_start_states": 1000, "per_step": false},
  "entries": [
    {"complexity": 1, "fitness": -29.8, "expressions": ["theta"]},
    {"complexity": 7, "fitness": -27.4, "expressions": ["3.1*theta + 0.4*theta_dot"]}
  ]
}
"""


def write(path: Path, document: dict | str) -> Path:
    path.write_text(document if isinstance(document, str) else json.dumps(document),
                    encoding="utf-8")
    return path


def spec_document() -> dict:
    return json.loads(SPEC_EXAMPLE)


def policy(text: str) -> Policy:
    return Policy.from_strings(text, VARIABLES, action_low=-1, action_high=1,
                               action_names=("force",))


DEFAULT_WEIGHTS = json.loads(SPEC_EXAMPLE)["complexity_weights"]


def make_front(entries, **overrides) -> ParetoFront:
    """A front of (complexity, model_return, policy or expression text) triples."""
    metadata = dict(benchmark="gprl/CartPole-v0", variables=VARIABLES, actions=["force"],
                    action_low=[-1.0], action_high=[1.0], fitness_info=FITNESS_INFO,
                    complexity_weights=DEFAULT_WEIGHTS)
    metadata.update(overrides)
    rows = [FrontEntry(c, r, policy(p) if isinstance(p, str) else p) for c, r, p in entries]
    return ParetoFront(tuple(rows), **metadata)


def save(path: Path, entries, **overrides) -> Path:
    return make_front(entries, **overrides).save(path)


# ---------------------------------------------------------------- reading


def test_load_front_reads_the_spec_example(tmp_path):
    front = load_front(write(tmp_path / "front.json", SPEC_EXAMPLE))
    assert isinstance(front, ParetoFront)
    assert front.benchmark == "gprl/CartPole-v0"
    assert front.variables == tuple(VARIABLES) and front.actions == ("force",)
    assert front.division_epsilon == 1e-6 and front.history == 0
    assert front.fitness_info["horizon"] == 100
    assert [(e.complexity, e.model_return) for e in front.entries] == [(1, -29.8), (7, -27.4)]
    simplest = front[1].policy  # indexed by complexity
    assert list(front) == list(front.entries) and len(front) == 2
    observations = np.array([[0.5, 2.0, 0.0, 0.0], [-3.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(simplest(observations), [[0.5], [-1.0]])
    np.testing.assert_allclose(front.entries[1].policy(observations),
                               [[1.0], [-1.0]])
    assert front.best().complexity == 7 and front.best(max_complexity=5).complexity == 1


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.update(format="gprl-front/2"),
         "was written by a newer gprl (format 'gprl-front/2'; this gprl reads 'gprl-front/1'); upgrade gprl"),
        (lambda d: d.update(format="gprl-policy/1"),
         "has format 'gprl-policy/1'; expected 'gprl-front/1' (is this a gprl file of another kind?)"),
        (lambda d: d.pop("format"), "has format None"),
        (lambda d: d.pop("protected_division_epsilon"),
         "lacks required keys protected_division_epsilon"),
        (lambda d: d.update(variables="theta"), "variables must be a non-empty list of names"),
        (lambda d: d.update(variables=["theta", "theta"]), "variables has duplicates ['theta']"),
        (lambda d: d.update(action_low=[-1.0, -1.0]),
         "action_low must be a list of 1 finite numbers"),
        (lambda d: d.update(history=-1), "history must be an integer >= 0"),
        (lambda d: d.update(history=True), "history must be an integer >= 0"),
        (lambda d: d.update(normalization={"mean": {"theta": 0.0}, "std": {"theta": 1.0}}),
         "normalization.mean must have one value per variable"),
        (lambda d: d.update(protected_division_epsilon="small"),
         "protected_division_epsilon must be a number >= 0"),
        (lambda d: d.update(entries={}), "entries must be a list"),
        (lambda d: d["entries"][1].pop("fitness"), "entries[1] lacks fitness"),
        (lambda d: d["entries"][0].update(expressions=["theta", "rho"]),
         "entries[0].expressions must be a list of 1 strings"),
        (lambda d: d["entries"][1].update(complexity="seven"),
         "entries[1].complexity must be a finite number"),
    ],
    ids=["newer-format", "other-format", "no-format", "missing-key", "variables-type", "duplicate-variable",
         "bounds-length", "negative-history", "boolean-history", "normalization-keys",
         "epsilon-type", "entries-type", "entry-key", "expression-count", "complexity-type"],
)
def test_load_front_refuses_invalid_files(tmp_path, change, message):
    document = spec_document()
    change(document)
    with pytest.raises(ValueError, match=re.escape(message)):
        load_front(write(tmp_path / "front.json", document))


def test_load_front_names_the_entry_with_an_unknown_variable(tmp_path):
    document = spec_document()
    document["entries"].append(
        {"complexity": 9, "fitness": -20.0, "expressions": ["theta + omega"]})
    with pytest.raises(ValueError, match=re.escape(
            "entries[2].expressions[0] is invalid: invalid expression 'theta + omega': "
            "unknown name 'omega' at position 8")):
        load_front(write(tmp_path / "front.json", document))


@pytest.mark.parametrize(
    "expression",
    ["__import__('os').system('touch pwned')", "theta.__class__", "open('x')", "'theta'"],
    ids=["import", "dunder", "call", "string"],
)
def test_load_front_never_executes_expressions(tmp_path, monkeypatch, expression):
    monkeypatch.chdir(tmp_path)
    document = spec_document()
    document["entries"][0]["expressions"] = [expression]
    with pytest.raises(ValueError, match=re.escape("entries[0].expressions[0] is invalid")):
        load_front(write(tmp_path / "front.json", document))
    assert not (tmp_path / "pwned").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", "is not valid JSON"),
        ('{"format": NaN}', "non-finite number NaN"),
        ('{"format": "gprl-front/1", "format": "gprl-front/1"}', "duplicate key 'format'"),
        ("[1, 2]", "must hold a JSON object"),
    ],
    ids=["syntax", "nan", "duplicate-key", "not-an-object"],
)
def test_load_front_refuses_malformed_json(tmp_path, text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        load_front(write(tmp_path / "front.json", text))


# ---------------------------------------------------------------- writing


def test_save_then_load_gives_the_same_policies(tmp_path):
    entries = [(7, -27.4, policy("3.1*theta + 0.4*theta_dot")), (1, -29.8, policy("theta")),
               (12, -20.5, policy("if(theta > 0 and rho < 1, tanh(theta / rho), -0.25)"))]
    path = save(tmp_path / "front.json", entries)
    front = load_front(path)
    assert [entry.complexity for entry in front.entries] == [1, 7, 12]  # sorted
    assert front.entries[2].policy == entries[2][2]
    observations = np.random.default_rng(0).normal(size=(50, 4))
    for (_, _, original), loaded in zip(sorted(entries, key=lambda e: e[0]), front.entries):
        np.testing.assert_array_equal(loaded.policy(observations), original(observations))
    assert json.loads(path.read_text())["format"] == FORMAT
    assert [p.name for p in tmp_path.iterdir()] == ["front.json"]  # no temporary file left


def test_saved_file_has_the_spec_layout(tmp_path):
    path = save(tmp_path / "front.json", [(1, -29.8, "theta")],
                complexity_weights={"variable": 1, "+": 1})
    document = json.loads(path.read_text())
    assert list(document) == ["format", "benchmark", "variables", "actions", "action_low",
                              "action_high", "history", "normalization",
                              "protected_division_epsilon", "complexity_weights", "fitness",
                              "entries"]
    assert document["entries"] == [{"complexity": 1, "fitness": -29.8,
                                    "expressions": ["theta"]}]
    assert '    {"complexity": 1, "fitness": -29.8, "expressions": ["theta"]}' in \
        path.read_text()


def test_save_front_with_history_and_normalization_round_trips(tmp_path):
    normalization = {"mean": {"p": 50.0, "h": 30.0}, "std": {"p": 20.0, "h": 10.0}}
    lagged = Policy.from_strings(["h_0 - 0.5*h_1", "p_1 / h_0"], ("p", "h"), history=2,
                                 action_low=[-1, -1], action_high=[1, 1],
                                 normalization=normalization, action_names=("dv", "dg"))
    path = save(tmp_path / "ib.json", [(5, -200.0, lagged)],
                benchmark="gprl/IndustrialBenchmark-v0", variables=["p", "h"],
                actions=["dv", "dg"], action_low=[-1, -1], action_high=[1, 1], history=2,
                normalization=lagged.normalization, fitness_info={"per_step": True})
    front = load_front(path)
    assert front.history == 2 and front.variables == ("p", "h")
    assert front.entries[0].policy == lagged
    assert front.normalization.to_dict() == normalization


@pytest.mark.parametrize(
    ("entries", "overrides", "error", "message"),
    [
        ([(1, float("-inf"), "theta")], {}, ValueError, "entries[0]: model_return is -inf"),
        ([(1, -1.0, Policy.from_strings(["theta", "rho"], VARIABLES, action_low=-1, action_high=1))],
         {}, ValueError, "2 expressions for 1 actions"),
        ([(1, -1.0, Policy.from_strings("theta", VARIABLES, action_low=-2, action_high=2))], {},
         ValueError, "the policy does not match the front's metadata: bounds"),
        ([(1, -1.0, "theta")], {"action_low": [2.0], "action_high": [3.0]}, ValueError,
         "the policy does not match the front's metadata: bounds"),
        ([(1, -1.0, "theta")], {"action_low": [2.0]}, ValueError,
         "action_low must be <= action_high"),
        ([(1, -1.0, "theta")], {"fitness_info": {"when": object()}}, ValueError,
         "fitness must be JSON-serialisable"),
    ],
    ids=["infinite-return", "expression-count", "policy-mismatch", "front-bounds", "bounds",
         "fitness-info"],
)
def test_save_front_refuses_bad_entries_and_writes_nothing(tmp_path, entries, overrides, error,
                                                           message):
    with pytest.raises(error, match=re.escape(message)):
        save(tmp_path / "front.json", entries, **overrides)
    assert list(tmp_path.iterdir()) == []


def test_save_front_replaces_an_existing_file(tmp_path):
    path = save(tmp_path / "front.json", [(1, -29.8, "theta")])
    save(path, [(3, -5.0, "rho")])
    assert [str(e.policy) for e in load_front(path).entries] == ["rho"]


# ---------------------------------------------------------------- tables


def test_tables_show_every_entry(tmp_path):
    front = load_front(write(tmp_path / "front.json", SPEC_EXAMPLE))
    frame = front.to_frame()
    assert list(frame.columns) == ["complexity", "model_return", "expression"]
    assert frame["expression"].tolist() == ["theta", "3.1*theta + 0.4*theta_dot"]
    text = front.table()
    assert text.splitlines()[0].split() == ["complexity", "model_return", "expression"]
    assert "3.1*theta + 0.4*theta_dot" in text and str(front) == text
    latex = front.to_latex()
    assert latex.startswith(r"\begin{tabular}{rrl}") and r"$3.1 \theta + 0.4 \theta_{dot}$" in latex
    assert "<table>" in front._repr_html_() and "gprl/CartPole-v0" in front._repr_html_()


# ---------------------------------------------------------------- the value type


def test_a_saved_front_loads_back_equal_with_the_same_frame(tmp_path):
    front = make_front([(7, -27.4, "3.123456789*theta + 0.4*theta_dot"), (1, -29.8, "theta")])
    loaded = load_front(front.save(tmp_path / "front.json"))
    assert loaded == front
    assert loaded.to_frame().equals(front.to_frame())
    assert loaded.table() == front.table() and loaded.to_latex() == front.to_latex()


def test_fronts_with_other_metadata_are_not_equal():
    entries = [(1, -29.8, "theta")]
    assert make_front(entries) != make_front(entries, benchmark=None)
    assert make_front(entries) != make_front([(1, -29.0, "theta")])


def test_tables_round_constants_to_four_digits_and_the_file_keeps_them_exact(tmp_path):
    front = make_front([(3, -27.4, "3.123456789*theta")])
    assert "3.123*theta" in front.table() and "3.123456789" not in front.table()
    assert "3.123" in front.to_latex() and "3.1234" not in front.to_latex()
    assert front.to_frame()["expression"][0] == "3.123456789*theta"
    assert "3.123456789*theta" in front.save(tmp_path / "front.json").read_text()


def test_front_is_indexed_by_complexity_and_select_picks_as_an_expert_would():
    front = make_front([(1, -29.8, "theta"), (5, -27.0, "2*theta + rho"), (9, -26.9, "2*theta + rho - rho_dot")])
    assert front[5].expression == "rho + 2*theta" and 5 in front and 4 not in front
    with pytest.raises(KeyError, match=re.escape("no entry of complexity 4; the front has complexities (1, 5, 9)")):
        front[4]
    assert front.select().complexity == 9
    assert front.select(max_complexity=6).complexity == 5
    assert front.select(min_return=-27.5).complexity == 5  # the simplest good enough
    with pytest.raises(ValueError, match="best return of -26.9"):
        front.select(min_return=0.0)


def test_a_front_refuses_two_entries_of_one_complexity():
    with pytest.raises(ValueError, match="one entry per complexity"):
        make_front([(1, -29.8, "theta"), (1, -29.0, "rho")])


def test_front_plot_draws_model_and_real_returns():
    import matplotlib

    matplotlib.use("Agg")
    import pandas as pd

    front = make_front([(1, -29.8, "theta"), (5, -27.0, "2*theta + rho")])
    real = pd.DataFrame({"complexity": [1, 5], "real_return": [-30.0, -28.0]})
    ax = front.plot(real=real)
    assert [line.get_label() for line in ax.get_lines()] == ["model return", "real return"]
    assert ax.get_xlabel() == "complexity"


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_every_saved_front_of_grown_policies_loads_back_to_the_same_actions(tmp_path_factory, seed):
    """The printer emits only the grammar: a front of random grown policies (with
    normalisation) saves, loads and acts as before, or saving refuses with a message."""
    from gprl.gp.init import grow_tree
    from gprl.gp.primitive_set import default_primitive_set

    names = ("x", "v", "w")
    primitive_set = default_primitive_set(names)
    rng = np.random.default_rng(seed)
    normalization = {"mean": {n: float(m) for n, m in zip(names, rng.normal(size=3))},
                     "std": {n: float(s) for n, s in zip(names, rng.uniform(0.5, 2, size=3))}}
    entries, seen = [], set()
    for _ in range(6):
        policy = Policy.from_tree(grow_tree(primitive_set, rng, int(rng.integers(1, 6))), primitive_set,
                                       action_low=-2.0, action_high=2.0, normalization=normalization)
        complexity = len(seen) + 1
        seen.add(complexity)
        entries.append(FrontEntry(complexity, float(-complexity), policy))
    front = ParetoFront(tuple(entries), benchmark=None, variables=names, actions=("a",), action_low=(-2.0,),
                             action_high=(2.0,), normalization=Policy.from_strings(
                                 "x", names, action_low=-2, action_high=2, normalization=normalization).normalization)
    path = tmp_path_factory.mktemp("front") / "front.json"
    try:
        front.save(path)
    except ValueError as error:  # outside the grammar (e.g. a power above 64): refused, never misprinted
        assert "cannot be written in the front format" in str(error) or "entries[" in str(error)
        return
    loaded = load_front(path)
    states = rng.normal(scale=3.0, size=(200, 3))
    for original, back in zip(front.entries, loaded.entries):
        np.testing.assert_allclose(back.policy(states), original.policy(states), rtol=1e-9, atol=1e-9)
