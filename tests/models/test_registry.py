"""Finding world models by name: built-ins through the same entry points as plugins."""

from __future__ import annotations

import re

import pytest

from gprl.exceptions import UnknownNameError
from gprl.models import MLPWorldModel, RecurrentWorldModel, TrueDynamicsModel, available, load_model, make


def test_make_builds_a_registered_model_with_its_keyword_arguments():
    model = make("mlp", hidden_sizes=(5, 5), seed=3)
    assert isinstance(model, MLPWorldModel)
    assert model.hidden_sizes == (5, 5) and model.seed == 3


def test_builtin_models_are_available():
    assert {"mlp", "recurrent", "true-dynamics", "linear"} <= set(available())
    assert isinstance(make("recurrent"), RecurrentWorldModel)
    assert isinstance(make("true-dynamics", benchmark="cart-pole"), TrueDynamicsModel)


def test_unknown_world_model_suggests_closest_name():
    expected = "no world model named 'mpl' in group 'gprl.world_models'. Did you mean 'mlp'?"
    with pytest.raises(UnknownNameError, match=re.escape(expected)):
        make("mpl")


def test_load_model_dispatches_on_the_saved_class(tmp_path):
    TrueDynamicsModel("gprl/CartPole-v0").save(tmp_path)
    assert isinstance(load_model(tmp_path), TrueDynamicsModel)


def test_load_model_of_an_empty_directory_says_what_is_missing(tmp_path):
    with pytest.raises(FileNotFoundError, match=re.escape("model.json is missing")):
        load_model(tmp_path)


def test_loading_with_the_wrong_class_names_the_right_call(tmp_path):
    TrueDynamicsModel("gprl/CartPole-v0").save(tmp_path)
    with pytest.raises(ValueError, match=re.escape("load it with gprl.models.load_model(directory)")):
        MLPWorldModel.load(tmp_path)


def test_saved_parameters_drop_progress_settings_and_refuse_foreign_arguments(tmp_path):
    import json

    import gprl

    data = gprl.collect_transitions("cart-pole", 500, seed=0)
    MLPWorldModel(seed=0, max_epochs=2, hidden_sizes=(4,)).fit(data).save(tmp_path)
    metadata_path = tmp_path / "model.json"
    metadata = json.loads(metadata_path.read_text())
    metadata["parameters"]["verbose"] = True  # a file from before progress replaced verbose
    metadata_path.write_text(json.dumps(metadata))
    assert load_model(tmp_path).hidden_sizes == (4,)
    metadata["parameters"]["device_map"] = "evil"
    metadata_path.write_text(json.dumps(metadata))
    with pytest.raises(ValueError, match=re.escape("parameters ['device_map'] are not arguments of MLPWorldModel")):
        load_model(tmp_path)
