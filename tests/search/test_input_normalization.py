"""Policy inputs normalised by the data, by a benchmark's named constants (the paper's IB
values) or by given ones; bad settings are refused with what to give instead."""

from __future__ import annotations

import numpy as np
import pytest

import gprl
from gprl.envs.registry import get_benchmark
from gprl.models.true_dynamics import TrueDynamicsModel
from gprl.search.estimator import GPRL
from gprl.search.input_normalization import resolve_normalization

IB_STATES = ("p", "v", "g", "h", "f", "c")


class Statistics:
    """Stands in for Transitions: only the statistics are read."""

    def state_mean(self):
        return np.arange(6.0)

    def state_std(self):
        return np.full(6, 2.0)


def resolve(setting, *, history=30, benchmark="industrial-benchmark", states=IB_STATES):
    return resolve_normalization(setting, state_names=states, history=history, transitions=Statistics(),
                                 benchmark=None if benchmark is None else get_benchmark(benchmark))


def test_the_papers_industrial_benchmark_constants_are_available_by_name():
    mean, std = resolve("paper")
    # Hein, Udluft & Runkler 2018, caption of Fig. 8, for p, v, g, h, f, c.
    assert mean.tolist() == [55.0, 48.75, 50.53, 49.45, 37.51, 166.33]
    assert std.tolist() == [28.72, 12.31, 29.91, 29.22, 31.17, 139.44]


def test_default_is_the_data_for_history_models_and_raw_values_otherwise():
    mean, std = resolve(None)
    assert mean.tolist() == list(range(6)) and std.tolist() == [2.0] * 6
    assert resolve(None, history=0) is None
    assert resolve(False) is None
    assert resolve(True)[0].tolist() == resolve("data")[0].tolist()


def test_given_constants_are_taken_in_state_order():
    given = {name: (float(index), 1.0 + index) for index, name in enumerate(reversed(IB_STATES))}
    mean, std = resolve(given)
    assert mean.tolist() == [5.0, 4.0, 3.0, 2.0, 1.0, 0.0]
    assert std.tolist() == [6.0, 5.0, 4.0, 3.0, 2.0, 1.0]


@pytest.mark.parametrize(("setting", "benchmark", "message"), [
    ("paper", "cart-pole", "'paper' is not defined for gprl/CartPole-v0; choose 'data', False"),
    ("papers", "industrial-benchmark", "choose 'data', 'paper', False"),
    ("paper", None, "not defined for data of no known benchmark"),
    ({"p": (0, 1)}, "industrial-benchmark", "missing: v, g, h, f, c"),
    ({**{name: (0, 1) for name in IB_STATES}, "q": (0, 1)}, "industrial-benchmark", "not states: q"),
    ({**{name: (0, 1) for name in IB_STATES}, "f": (0, 0)}, "industrial-benchmark", "normalize_inputs['f'] needs"),
    ({**{name: (0, 1) for name in IB_STATES}, "c": 3.0}, "industrial-benchmark", "must be a pair (mean, std)"),
])
def test_bad_settings_are_refused_with_what_to_give(setting, benchmark, message):
    states = IB_STATES if benchmark != "cart-pole" else ("theta", "theta_dot", "rho", "rho_dot")
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        resolve(setting, benchmark=benchmark, states=states)


def test_a_search_feeds_and_saves_the_given_normalisation_and_honours_the_constant_probability():
    data = gprl.collect_transitions("gprl/MountainCar-v0", 500, seed=0)
    model = TrueDynamicsModel("gprl/MountainCar-v0")
    given = {"rho": (-0.5, 0.5), "rho_dot": (0.0, 0.05)}
    search = GPRL(population_size=12, n_generations=0, n_start_states=8, horizon=20, normalize_inputs=given,
                  constant_probability=1.0).fit(model, data)
    front = search.pareto_front_
    assert front.normalization.to_dict() == {"mean": {"rho": -0.5, "rho_dot": 0.0},
                                             "std": {"rho": 0.5, "rho_dot": 0.05}}
    variables = {"rho", "rho_dot"}
    assert not any(node.name in variables for individual in search.population_ for tree in individual for node in tree)
    with pytest.raises(ValueError, match="constant_probability must be in"):
        GPRL(constant_probability=1.5).fit(model, data)
