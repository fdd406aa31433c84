"""Plugins of every entry-point group: found by name, used by the search, checked, blamed on their distribution.

Each test registers its plugins through a fake distribution under ``tmp_path`` (a
``fake-0.0.0.dist-info`` folder next to a module), so nothing is installed.
"""

from __future__ import annotations

import re
import sys
import textwrap

import numpy as np
import pytest
import torch

import gprl
from gprl import plugins
from gprl.cli.main import main
from gprl.exceptions import PluginError, UnknownNameError
from gprl.gp import PolicyIndividual, default_primitive_set, tree_from_prefix_string
from gprl.models import TrueDynamicsModel, load_model, make
from gprl.search.loop import operator_counts
from gprl_plugins.linear import LinearWorldModel
from gprl_plugins.mutation import MultiScaleConstantMutation

MODULE = "fake_gprl_plugin"

PLUGIN_MODULE = '''
import numpy as np
import torch

from gprl.gp import GaussianConstantMutation, Primitive, TournamentSelection, default_primitive_set
from gprl.models import StepResult
from gprl_plugins.linear import LinearWorldModel


class ConstantModel:
    """Stays where it is; enough of a world model for the registry."""

    history = 0

    def __init__(self, *, offset=0.0):
        self.offset = offset

    def fit(self, transitions):
        return self

    def step(self, states, actions):
        return StepResult(states + self.offset, states[:, 0] * 0, states[:, 0] != states[:, 0])

    def save(self, directory):
        return directory

    @classmethod
    def load(cls, directory):
        return cls()


class NoStep:
    def fit(self, transitions):
        return self

    def save(self, directory):
        return directory

    @classmethod
    def load(cls, directory):
        return cls()


class HeavyRidgeLinear(LinearWorldModel):
    """A world-model subclass: the plugin's linear model with a stronger default penalty."""

    registry_name = "heavy-ridge-linear"

    def __init__(self, *, ridge=1e-3, seed=0, device="cpu"):
        super().__init__(ridge=ridge, seed=seed, device=device)


class CountingMutation(GaussianConstantMutation):
    """The paper's mutation, counting the loop's calls of both halves of the role."""

    built_with = []
    proposed = []
    selected = []

    def __init__(self, n_copies=10, relative_sigma=0.1):
        super().__init__(n_copies, relative_sigma)
        CountingMutation.built_with.append(n_copies)

    def __call__(self, individual, rng):
        copies = super().__call__(individual, rng)
        CountingMutation.proposed.append(len(copies))
        return copies

    def select_improvement(self, original, copies):
        CountingMutation.selected.append(len(copies))
        return super().select_improvement(original, copies)


class CountingSelection(TournamentSelection):
    calls = []

    def __call__(self, individuals, k, rng):
        CountingSelection.calls.append(k)
        return super().__call__(individuals, k, rng)


def make_selection(individuals, k, rng):
    """A function, not a class: entry points of gprl.operators must be classes."""
    return list(individuals[:k])


class ProposeOnly:
    """A mutation without select_improvement."""

    def __init__(self, n_copies):
        self.n_copies = n_copies

    def __call__(self, individual, rng):
        return []


class TwoArgumentSelection:
    """A selection that forgets k."""

    def __init__(self, size):
        self.size = size

    def __call__(self, individuals, rng):
        return list(individuals)


class NotCallable:
    def __init__(self, size):
        self.size = size


def _square_numpy(a):
    return np.minimum(a * a, 1e6)


def _square_torch(a):
    return torch.clamp(a * a, max=1e6)


def _square_sympy(a):
    import sympy

    return sympy.Min(a ** 2, 10 ** 6)


def with_square(variable_names):
    """A primitive set factory: the paper's set plus a bounded square."""
    primitive_set = default_primitive_set(variable_names)
    primitive_set.add_primitive(Primitive("square", (float,), float, _square_numpy, _square_torch, _square_sympy, 2))
    return primitive_set


def no_primitive_set(variable_names):
    return list(variable_names)


NOT_A_FACTORY = 3
'''

ENTRY_POINTS = """
[gprl.world_models]
constant = fake_gprl_plugin:ConstantModel
no-step = fake_gprl_plugin:NoStep
missing = fake_gprl_plugin:DoesNotExist
heavy-ridge-linear = fake_gprl_plugin:HeavyRidgeLinear

[gprl.operators]
counting-mutation = fake_gprl_plugin:CountingMutation
counting-selection = fake_gprl_plugin:CountingSelection
function-selection = fake_gprl_plugin:make_selection
propose-only = fake_gprl_plugin:ProposeOnly
two-argument-selection = fake_gprl_plugin:TwoArgumentSelection
not-callable = fake_gprl_plugin:NotCallable

[gprl.primitives]
square = fake_gprl_plugin:with_square
no-primitive-set = fake_gprl_plugin:no_primitive_set
not-a-factory = fake_gprl_plugin:NOT_A_FACTORY
"""

SMALL = dict(population_size=20, n_generations=2, n_start_states=8, horizon=30, n_mutation_copies=3, seed=0)


@pytest.fixture
def fake_distribution(tmp_path, monkeypatch):
    """A distribution 'fake' with plugins in every group, importable without installing anything.

    Returns the plugin module, freshly imported, so its call counters start empty.
    """
    (tmp_path / f"{MODULE}.py").write_text(PLUGIN_MODULE)
    info = tmp_path / "fake-0.0.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake\nVersion: 0.0.0\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(ENTRY_POINTS))
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop(MODULE, None)
    import importlib

    yield importlib.import_module(MODULE)
    sys.modules.pop(MODULE, None)


@pytest.fixture(scope="module")
def mountain_car():
    data = gprl.collect_transitions("gprl/MountainCar-v0", 1000, seed=0)
    return TrueDynamicsModel("gprl/MountainCar-v0"), data


# ---------------------------------------------------------------------------- every group
@pytest.mark.parametrize("group", plugins.GROUPS)
def test_every_group_has_its_built_ins_registered(group):
    assert plugins.available(group), f"nothing registered in {group}; reinstall with pip install -e ."


def test_unknown_name_suggests_the_closest_registered_one(mountain_car):
    with pytest.raises(UnknownNameError, match=re.escape("Did you mean 'trigonometric'?")):
        gprl.GPRL(primitives="trigonometrc", **SMALL).fit(*mountain_car)


# ---------------------------------------------------------------------------- gprl.world_models
def test_plugin_world_model_loads_by_name(fake_distribution):
    model = make("constant", offset=1.0)
    result = model.step(torch.zeros(3, 2), torch.zeros(3, 1))
    assert torch.equal(result.next_states, torch.ones(3, 2))


def test_plugin_class_without_step_is_rejected_naming_its_distribution(fake_distribution):
    with pytest.raises(PluginError, match=re.escape("world model 'no-step' from distribution 'fake'")) as error:
        make("no-step")
    assert "lacks step" in str(error.value)


def test_plugin_that_fails_to_import_names_its_distribution(fake_distribution):
    with pytest.raises(PluginError, match=re.escape("from distribution 'fake'")):
        make("missing")


def test_world_model_subclass_is_made_by_name_and_saved_models_load_as_it(fake_distribution, tmp_path):
    data = gprl.collect_transitions("gprl/CartPole-v0", 1000, seed=0)
    model = make("heavy-ridge-linear").fit(data)
    assert type(model) is fake_distribution.HeavyRidgeLinear and model.ridge == 1e-3
    loaded = load_model(model.save(tmp_path / "model"))
    assert type(loaded) is fake_distribution.HeavyRidgeLinear


def test_world_model_subclass_is_chosen_on_the_command_line(fake_distribution, tmp_path, capsys):
    data = tmp_path / "cp.parquet"
    gprl.collect_transitions("cart-pole", 1000, seed=0).save(data)
    out = tmp_path / "model"
    assert main(["fit", str(data), "--world-model", "heavy-ridge-linear", "--out", str(out),
                 "--rollout-steps", "5", "--no-progress"]) == 0
    assert "fitted heavy-ridge-linear world model" in capsys.readouterr().out
    assert type(load_model(out)) is fake_distribution.HeavyRidgeLinear


def test_example_linear_plugin_fits_steps_and_round_trips(tmp_path):
    data = gprl.collect_transitions("gprl/CartPole-v0", 2000, seed=0)
    model = make("linear").fit(data)
    assert isinstance(model, LinearWorldModel)
    errors = model.generalisation_errors_.set_index("variable")
    assert (errors["relative_delta_rmse"] < 0.3).all(), errors  # "no change" scores >= 1
    model.save(tmp_path)
    loaded = load_model(tmp_path)
    states, actions = torch.as_tensor(data.states[:40]), torch.as_tensor(data.actions[:40])
    for original, restored in zip(model.step(states, actions), loaded.step(states, actions)):
        assert torch.equal(original, restored)
    assert torch.load(tmp_path / "weights.pt", weights_only=True).keys() == {"coefficients"}


# ---------------------------------------------------------------------------- gprl.operators
def test_mutation_subclass_chosen_by_name_proposes_and_picks_for_the_search(fake_distribution, mountain_car):
    gprl.GPRL(operators={"mutation": "counting-mutation"}, **SMALL).fit(*mountain_car)
    mutation = fake_distribution.CountingMutation
    assert mutation.built_with == [SMALL["n_mutation_copies"]]
    n_mutations = operator_counts(SMALL["population_size"], gprl.GPRL().rates())["mutation"]
    assert len(mutation.proposed) == SMALL["n_generations"] * n_mutations
    # The loop asks the plugged-in operator, not the built-in class, what survives.
    assert mutation.selected == mutation.proposed


@pytest.mark.parametrize(("local_search", "calls_per_generation"), [("best", 2), ("tournament", 4)])
def test_selection_subclass_chosen_by_name_selects_for_every_role(fake_distribution, mountain_car, local_search,
                                                                  calls_per_generation):
    fake_distribution.CountingSelection.calls.clear()
    gprl.GPRL(operators={"selection": "counting-selection"}, local_search=local_search, **SMALL).fit(*mountain_car)
    # crossover and reproduction select once per generation; cancellation and mutation too with
    # tournament local search (the paper's takes the best instead)
    assert len(fake_distribution.CountingSelection.calls) == calls_per_generation * SMALL["n_generations"]


@pytest.mark.parametrize(
    ("role", "name", "reason"),
    [
        ("selection", "function-selection", "expected an operator class for role 'selection'"),
        ("mutation", "propose-only", "class ProposeOnly does not implement MutationOperator: it has no method "
                                     "select_improvement, but the loop calls mutation.select_improvement(original, proposals)"),
        ("selection", "two-argument-selection", "it cannot be called as selection(population, k, rng)"),
        ("selection", "not-callable", "class NotCallable does not implement SelectionOperator: it is not callable"),
        ("crossover", "counting-mutation", "it cannot be called as crossover(parent1, parent2, rng)"),
    ],
    ids=["function", "no-select-improvement", "wrong-arity", "not-callable", "wrong-role"],
)
def test_operator_that_does_not_implement_its_role_is_refused_naming_its_distribution(
    fake_distribution, mountain_car, role, name, reason
):
    with pytest.raises(PluginError, match=re.escape(f"operator {name!r} from distribution 'fake'")) as error:
        gprl.GPRL(operators={role: name}, **SMALL).fit(*mountain_car)
    assert reason in str(error.value)


def test_example_multi_scale_mutation_is_chosen_by_name(mountain_car, monkeypatch):
    proposals = []
    original_propose = MultiScaleConstantMutation.propose

    def counted(self, individual, rng, n_copies=None):
        proposals.append(self.scales)
        return original_propose(self, individual, rng, n_copies)

    monkeypatch.setattr(MultiScaleConstantMutation, "propose", counted)
    gprl.GPRL(operators={"mutation": "multi-scale-constant-mutation"}, **SMALL).fit(*mountain_car)
    assert proposals and set(proposals) == {(0.01, 0.1, 1.0)}


# ---------------------------------------------------------------------------- gprl.primitives
def test_primitive_set_factory_chosen_by_name_is_the_search_s(fake_distribution, mountain_car):
    search = gprl.GPRL(primitives="square", **SMALL).fit(*mountain_car)
    assert "square" in search.primitive_set_.primitives
    assert search.primitive_set_.variable_names == mountain_car[0].state_names


def test_primitive_factory_returning_no_primitive_set_is_refused(fake_distribution, mountain_car):
    with pytest.raises(TypeError, match=re.escape("must return a gprl.gp.PolicyPrimitiveSet")):
        gprl.GPRL(primitives="no-primitive-set", **SMALL).fit(*mountain_car)


def test_primitive_entry_point_that_is_not_callable_is_refused_naming_its_distribution(fake_distribution, mountain_car):
    with pytest.raises(PluginError, match=re.escape("primitive set 'not-a-factory' from distribution 'fake'")):
        gprl.GPRL(primitives="not-a-factory", **SMALL).fit(*mountain_car)


def test_example_trigonometric_primitives_are_chosen_by_name(mountain_car):
    search = gprl.GPRL(primitives="trigonometric", **SMALL).fit(*mountain_car)
    assert {"sin", "cos"} <= set(search.primitive_set_.primitives)
    observations = mountain_car[1].states[:5]
    for candidate in search.pareto_front_:
        assert np.all(np.isfinite(candidate.policy(observations)))


def test_example_multi_scale_mutation_cycles_its_step_sizes():
    primitive_set = default_primitive_set(("x",))
    original = PolicyIndividual([tree_from_prefix_string("mul(x, 2.0)", primitive_set)])
    mutation = MultiScaleConstantMutation(4, scales=(1e-12, 1.0))
    copies = mutation(original, np.random.default_rng(0))
    constants = [copy[0][2].value for copy in copies]
    assert len(copies) == 4 and all(not copy.fitness.valid for copy in copies)
    assert constants[0] == pytest.approx(2.0, rel=1e-9) and constants[2] == pytest.approx(2.0, rel=1e-9)
    assert abs(constants[1] - 2.0) > 1e-6 and abs(constants[3] - 2.0) > 1e-6


def test_example_multi_scale_mutation_refuses_a_non_positive_scale():
    with pytest.raises(ValueError, match=re.escape("scales must be positive finite numbers, got (0.1, 0.0).")):
        MultiScaleConstantMutation(3, scales=(0.1, 0.0))
