"""The experiment settings table (gprl/settings.py): the paper's scales, and one place for them."""

from __future__ import annotations

import json
import re

import pytest

from gprl.settings import MAX_CONFIG_BYTES, ExperimentSettings, experiment_settings

# Table 2 of Hein, Udluft & Runkler (2018), "Population/generations/training states for GPRL".
TABLE_2 = {
    "mountain-car": (100, 1_000, 1_000),
    "cart-pole": (1_000, 1_000, 1_000),
    "industrial-benchmark": (1_000, 1_000, 100),
}


@pytest.mark.parametrize("benchmark", sorted(TABLE_2))
def test_the_paper_scale_is_table_2(benchmark):
    settings = experiment_settings(benchmark, "paper")
    assert (settings.population_size, settings.n_generations, settings.n_start_states) == TABLE_2[benchmark]


def test_settings_survive_their_json_form_and_refuse_unknown_names():
    settings = experiment_settings("cart-pole", "smoke", seed=3)
    assert ExperimentSettings.from_dict(settings.to_dict()) == settings
    with pytest.raises(ValueError, match=re.escape("unknown experiment setting(s) populaton_size")):
        settings.replace(populaton_size=5)


def test_a_run_directorys_settings_are_read_back_and_a_broken_file_is_named(tmp_path):
    settings = experiment_settings("mountain-car", "quick", seed=2)
    (tmp_path / "config.json").write_text(json.dumps(settings.to_dict()))
    assert ExperimentSettings.read(tmp_path) == settings
    (tmp_path / "config.json").write_text('{"benchmark": "mountain-car", ')
    with pytest.raises(ValueError, match=re.escape(f"{tmp_path / 'config.json'}: not valid JSON settings")):
        ExperimentSettings.read(tmp_path)
    (tmp_path / "config.json").write_text(" " * (MAX_CONFIG_BYTES + 1))
    with pytest.raises(ValueError, match="too large for run settings"):
        ExperimentSettings.read(tmp_path / "config.json")


def test_a_gymnasium_env_gets_the_generic_rows_with_data_start_states():
    settings = experiment_settings("Pendulum-v1", "quick")
    assert settings.benchmark == "Pendulum-v1" and settings.start_states == "data"
    assert settings.horizon == 200 and settings.gamma is None  # the env's spec; the discount is the user's


def test_an_unknown_scale_is_refused():
    with pytest.raises(ValueError, match="scale must be one of smoke, quick, paper"):
        experiment_settings("cart-pole", "huge")
