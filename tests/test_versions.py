"""Every versioned file gprl reads refuses one from a newer gprl with one line saying so.

Fronts, policies and checkpoints carry a format tag, data sidecars (and Parquet metadata),
model descriptions and run configs an integer ``format_version``; each reader is fed the next
version and must name the file, the version found and the one it reads.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest

import gprl
from gprl.cli.main import main
from gprl.settings import ExperimentSettings, experiment_settings
from gprl.versions import check_format_tag, check_format_version

ROOT = Path(__file__).resolve().parents[1]
FRONT = ROOT / "results/cart-pole/run-seed0/front.json"


def one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_a_newer_front_is_refused_on_the_command_line(tmp_path, capsys) -> None:
    path = tmp_path / "front.json"
    path.write_text(json.dumps({**json.loads(FRONT.read_text()), "format": "gprl-front/2"}))
    assert main(["evaluate", str(path), "--no-progress"]) == 2
    assert one_line_error(capsys) == (f"gprl evaluate: error: front file '{path}': was written by a newer gprl "
                                      "(format 'gprl-front/2'; this gprl reads 'gprl-front/1'); upgrade gprl to "
                                      "read it.")


def test_a_newer_policy_is_refused(tmp_path) -> None:
    path = gprl.load_front(FRONT).best().policy.save(tmp_path / "policy.json")
    path.write_text(path.read_text().replace('"gprl-policy/1"', '"gprl-policy/12"'))
    with pytest.raises(ValueError, match=re.escape("was written by a newer gprl (format 'gprl-policy/12'")):
        gprl.Policy.load(path)


def test_a_newer_checkpoint_is_refused(tmp_path) -> None:
    from gprl.search.checkpoint import read_checkpoint

    path = tmp_path / "checkpoint.json"
    path.write_text(json.dumps({"format": "gprl-checkpoint/2"}))
    with pytest.raises(ValueError, match=re.escape(f"checkpoint {path}: was written by a newer gprl (format "
                                                   "'gprl-checkpoint/2'; this gprl reads 'gprl-checkpoint/1')")):
        read_checkpoint(path)


@pytest.fixture(scope="module")
def small_data() -> gprl.Transitions:
    return gprl.collect_transitions("mountain-car", 200, seed=0, episode_length=20, progress=False)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_newer_data_metadata_is_refused_on_the_command_line(tmp_path, capsys, small_data, suffix) -> None:
    path = small_data.save(tmp_path / f"data{suffix}")
    if suffix == ".csv":
        sidecar = tmp_path / "data.csv.meta.json"
        sidecar.write_text(json.dumps({**json.loads(sidecar.read_text()), "format_version": 2}))
        where = sidecar
    else:
        table = pq.read_table(path)
        metadata = json.loads(table.schema.metadata[b"gprl"])
        pq.write_table(table.replace_schema_metadata({b"gprl": json.dumps({**metadata, "format_version": 2})}), path)
        where = path
    assert main(["fit", str(path), "--no-progress"]) == 2
    assert (f"metadata in {where} was written by a newer gprl (transitions format_version 2; this gprl reads up "
            "to 1); upgrade gprl to read it.") in one_line_error(capsys)


def test_a_data_format_version_must_be_a_positive_integer(tmp_path, small_data) -> None:
    small_data.save(tmp_path / "data.csv")
    sidecar = tmp_path / "data.csv.meta.json"
    sidecar.write_text(json.dumps({**json.loads(sidecar.read_text()), "format_version": True}))
    with pytest.raises(ValueError, match=re.escape("has format_version 'True'; expected a positive integer")):
        gprl.Transitions.load(tmp_path / "data.csv")


def test_a_newer_model_is_refused_on_the_command_line(tmp_path, capsys) -> None:
    directory = tmp_path / "model"
    directory.mkdir()
    (directory / "model.json").write_text(json.dumps({"class": "MLPWorldModel", "format_version": 2}))
    assert main(["run", "mountain-car", "--scale", "smoke", "--model", str(directory), "--out", str(tmp_path / "run"),
                 "--no-progress"]) == 2
    assert one_line_error(capsys) == (f"gprl run: error: {directory / 'model.json'} was written by a newer gprl "
                                      "(model format 2; this gprl reads up to 1); upgrade gprl to load it.")


def test_a_newer_run_config_is_refused_on_resume(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    run.mkdir()
    settings = experiment_settings("mountain-car", "smoke")
    assert settings.to_dict()["format_version"] == 1
    (run / "config.json").write_text(json.dumps({**settings.to_dict(), "format_version": 2}))
    assert main(["run", "mountain-car", "--scale", "smoke", "--out", str(run), "--resume", "--no-progress"]) == 2
    assert one_line_error(capsys) == (f"gprl run: error: {run / 'config.json'} was written by a newer gprl "
                                      "(format_version 2; this gprl reads up to 1); upgrade gprl to read it.")


def test_a_run_config_from_before_versions_still_loads() -> None:
    shared = ROOT / "results/cart-pole/shared/config.json"
    values = json.loads(shared.read_text()) if shared.is_file() else {"benchmark": "gprl/CartPole-v0"}
    values.pop("format_version", None)
    assert ExperimentSettings.from_dict(values).benchmark == "gprl/CartPole-v0"


@pytest.mark.parametrize("found, message", [
    ("gprl-front/10", "was written by a newer gprl"),
    ("gprl-front/" + "9" * 5000, "was written by a newer gprl"),  # no int() of a huge string
    ("gprl-front/0", "is this a gprl file of another kind?"),
    ("gprl-front/x", "is this a gprl file of another kind?"),
    (7, "has format 7;"),
])
def test_format_tags_name_newer_versions_and_other_kinds(found, message) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        check_format_tag(found, "gprl-front/1", "f.json")
    check_format_tag("gprl-front/1", "gprl-front/1", "f.json")


@pytest.mark.parametrize("found", [0, -1, 1.0, True, "1"])
def test_a_format_version_is_a_positive_integer(found) -> None:
    with pytest.raises(ValueError, match=re.escape("format_version must be a positive integer")):
        check_format_version(found, 1, "f.json")
    assert check_format_version(None, 1, "f.json", missing=1) == 1
