"""Tests for gprl.gp.hall_of_fame and the text forms of trees (prefix strings, front-format text)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from gprl.gp.complexity import ComplexityWeights
from gprl.gp.individual import PolicyIndividual, check_tree, tree_from_prefix_string, tree_to_text
from gprl.gp.init import grow_tree
from gprl.gp.hall_of_fame import HallOfFameEntry, ParetoHallOfFame
from gprl.gp.primitive_set import default_primitive_set

VARIABLES = ("theta", "rho")
PRIMITIVE_SET = default_primitive_set(VARIABLES)


def individual(*texts: str, fitness: float | None = None) -> PolicyIndividual:
    result = PolicyIndividual(tree_from_prefix_string(t, PRIMITIVE_SET) for t in texts)
    if fitness is not None:
        result.fitness.values = (fitness,)
    return result


# complexity 1, 3, 5, 7 under the paper's table
SIMPLE, SMALL, MEDIUM, LARGE = "theta", "add(theta, rho)", "add(add(theta, rho), 1.0)", \
    "add(add(theta, rho), mul(rho, 2.0))"


def test_hall_of_fame_keeps_the_best_per_complexity():
    hall = ParetoHallOfFame()
    hall.update([individual(SMALL, fitness=-5.0), individual("sub(theta, rho)", fitness=-2.0),
                 individual("mul(theta, rho)", fitness=-9.0)])
    assert [(c, f, str(i[0])) for c, f, i in hall.entries()] == [(3, -2.0, "sub(theta, rho)")]


def test_a_later_equal_fitness_does_not_replace_the_entry():
    hall = ParetoHallOfFame()
    hall.update([individual(SMALL, fitness=-5.0)])
    hall.update([individual("sub(theta, rho)", fitness=-5.0)])
    assert str(hall.entries()[0][2][0]) == SMALL


def test_front_drops_dominated_entries():
    hall = ParetoHallOfFame()
    hall.update([individual(SIMPLE, fitness=-10.0), individual(SMALL, fitness=-5.0),
                 individual(MEDIUM, fitness=-7.0), individual(LARGE, fitness=-1.0)])
    front = hall.front()
    assert len(hall) == 4
    assert [c.complexity for c in front] == [1, 3, 7]
    assert [c.model_return for c in front] == [-10.0, -5.0, -1.0]


def test_front_drops_an_entry_that_only_ties_a_simpler_one():
    hall = ParetoHallOfFame()
    hall.update([individual(SIMPLE, fitness=-3.0), individual(SMALL, fitness=-3.0)])
    assert [c.complexity for c in hall.front()] == [1]


def test_unevaluated_and_nan_individuals_are_ignored():
    hall = ParetoHallOfFame()
    hall.update([individual(SIMPLE), individual(SMALL, fitness=float("nan"))])
    assert len(hall) == 0 and len(hall.front()) == 0


def test_stored_entries_are_independent_of_the_population():
    member = individual("add(theta, 1.5)", fitness=1.0)
    hall = ParetoHallOfFame()
    hall.update([member])
    member[0] = tree_from_prefix_string("rho", PRIMITIVE_SET)
    member.fitness.values = (99.0,)
    assert [str(tree) for tree in hall.front()[0].trees] == ["add(theta, 1.5)"]
    assert hall.front()[0].model_return == 1.0


def test_complexity_uses_the_given_weights():
    hall = ParetoHallOfFame(ComplexityWeights({"+": 10}))
    hall.update([individual(SMALL, fitness=0.0)])
    assert hall.front()[0].complexity == 12


def test_entries_hold_one_tree_per_action_and_the_summed_complexity():
    hall = ParetoHallOfFame()
    hall.update([individual("theta", "mul(rho, 2.0)", fitness=0.5)])
    entry = hall.front()[0]
    assert isinstance(entry, HallOfFameEntry)
    assert [str(t) for t in entry.trees] == ["theta", "mul(rho, 2.0)"]
    assert entry.complexity == 4 and entry.model_return == 0.5


def test_front_entries_are_frozen():
    hall = ParetoHallOfFame()
    hall.update([individual(SIMPLE, fitness=-10.0)])
    with pytest.raises(AttributeError):
        hall.front()[0].complexity = 2  # type: ignore[misc]


def test_hall_of_fame_state_round_trips_through_json():
    hall = ParetoHallOfFame()
    hall.update([individual(SIMPLE, fitness=-10.0), individual("add(theta, -0.1234567891)",
                                                               fitness=-5.0),
                 individual("if_then_else(gt(theta, 1e-05), rho, False)".replace(
                     "False", "1.0"), fitness=-1.0)])
    restored = ParetoHallOfFame.from_state(json.loads(json.dumps(hall.state())), PRIMITIVE_SET)
    assert restored.front() == hall.front()
    assert [str(t) for c in restored.front() for t in c.trees] == \
        [str(t) for c in hall.front() for t in c.trees]


def test_a_foreign_state_is_refused():
    with pytest.raises(ValueError, match="not a hall-of-fame state"):
        ParetoHallOfFame.from_state({"entries": []}, PRIMITIVE_SET)


# ---------------------------------------------------------------------------- prefix strings


def random_trees(n: int, seed: int, **selection):
    primitive_set = default_primitive_set(VARIABLES, **selection)
    rng = np.random.default_rng(seed)
    return primitive_set, [grow_tree(primitive_set, rng, int(rng.integers(0, 6))) for _ in range(n)]


@pytest.mark.parametrize("selection", [{}, {"exclude": ["true", "false"]}], ids=["all", "no-bool"])
def test_prefix_strings_round_trip(selection):
    primitive_set, trees = random_trees(400, seed=0, **selection)
    for tree in trees:
        parsed = tree_from_prefix_string(str(tree), primitive_set)
        check_tree(parsed, primitive_set)
        assert str(parsed) == str(tree)
        assert [n.name for n in parsed] == [n.name for n in tree]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("add(theta)", "expected ',' but found ')' at position 9"),
        ("foo(theta)", "unknown node 'foo' at position 0"),
        ("gt(theta, rho)", "node 'gt' at position 0 of 'gt(theta, rho)' returns bool where "
                           "float is needed"),
        ("add(theta, rho) rho", "unexpected 'rho' at position 16"),
        ("__import__(os)", "unknown node '__import__'"),
        ("open('x')", "unexpected character \"'\" at position 5"),
        ("theta.real", "unexpected character '.'"),
        ("if_then_else(1.0, theta, rho)", "number 1.0 at position 13"),
        ("add(theta, ", "ends early"),
        ("z", "constants are written as numbers"),
    ],
)
def test_malformed_prefix_strings_are_refused_with_the_position(text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        tree_from_prefix_string(text, PRIMITIVE_SET)


# ---------------------------------------------------------------------------- front-format text


@pytest.mark.parametrize(
    ("prefix", "text"),
    [
        ("sub(theta, sub(rho, 1.0))", "theta - (rho - 1.0)"),
        ("sub(sub(theta, rho), 1.0)", "theta - rho - 1.0"),
        ("mul(add(theta, rho), -2.5)", "(theta + rho) * -2.5"),
        ("div(theta, mul(rho, rho))", "theta / (rho * rho)"),
        ("if_then_else(and_(gt(theta, 0.0), True), tanh(rho), abs(theta))",
         "if(theta > 0.0 and True, tanh(rho), abs(theta))"),
        ("if_then_else(and_(or_(False, lt(theta, rho)), True), rho, theta)",
         "if((False or theta < rho) and True, rho, theta)"),
        ("if_then_else(or_(True, or_(False, True)), rho, theta)",
         "if(True or (False or True), rho, theta)"),
    ],
)
def test_tree_to_text_writes_the_front_format_grammar(prefix, text):
    assert tree_to_text(tree_from_prefix_string(prefix, PRIMITIVE_SET)) == text


_SYMBOL_NAMES = {"+": "add", "-": "sub", "*": "mul", "/": "div", ">": "gt", "<": "lt",
                 "and": "and_", "or": "or_"}
_FUNCTION_NAMES = {"tanh": "tanh", "abs": "abs", "if": "if_then_else"}
_LEVELS = [("or",), ("and",), (">", "<"), ("+", "-"), ("*", "/")]


class _ReferenceParser:
    """A straight transcription of the front-format grammar, producing DEAP prefix text."""

    def __init__(self, text: str) -> None:
        self.tokens = re.findall(r"(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?|[A-Za-z_]\w*|[-+*/<>(),]",
                                 text)
        self.index = 0

    def peek(self):
        return self.tokens[self.index] if self.index < len(self.tokens) else None

    def take(self):
        self.index += 1
        return self.tokens[self.index - 1]

    def parse(self) -> str:
        result = self.binary(0)
        assert self.peek() is None
        return result

    def binary(self, level: int) -> str:
        if level == len(_LEVELS):
            return self.unary()
        left = self.binary(level + 1)
        while self.peek() in _LEVELS[level]:
            symbol = self.take()
            left = f"{_SYMBOL_NAMES[symbol]}({left}, {self.binary(level + 1)})"
            if _LEVELS[level] == (">", "<"):
                break  # comparisons do not chain
        return left

    def unary(self) -> str:
        if self.peek() == "-":
            self.take()
            return repr(-float(self.take()))
        token = self.take()
        if token == "(":
            inner = self.binary(0)
            assert self.take() == ")"
            return inner
        if token in _FUNCTION_NAMES:
            assert self.take() == "("
            arguments = [self.binary(0)]
            while self.peek() == ",":
                self.take()
                arguments.append(self.binary(0))
            assert self.take() == ")"
            return f"{_FUNCTION_NAMES[token]}({', '.join(arguments)})"
        if token[0].isdigit() or token[0] == ".":
            return repr(float(token))
        return token  # a variable, True or False


def test_tree_to_text_parses_back_to_the_same_tree():
    _, trees = random_trees(500, seed=1)
    for tree in trees:
        assert _ReferenceParser(tree_to_text(tree)).parse() == str(tree)


def test_user_primitives_print_with_their_symbol():
    import sympy

    from gprl.gp.primitive import Primitive

    primitive_set = default_primitive_set(VARIABLES)
    primitive_set.add_primitive(Primitive("sine", (float,), float, np.sin, lambda a: a.sin(),
                                          sympy.sin, complexity=3, symbol="sin"))
    hall = ParetoHallOfFame(primitive_set=primitive_set)
    member = PolicyIndividual([tree_from_prefix_string("sine(add(theta, rho))", primitive_set)])
    member.fitness.values = (1.0,)
    hall.update([member])
    assert tree_to_text(hall.front()[0].trees[0], primitive_set) == "sin(theta + rho)"
    assert hall.front()[0].complexity == 3 + 3
