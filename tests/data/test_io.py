"""Tests of gprl.data.io: CSV with a sidecar, Parquet with schema metadata, bad files."""

from __future__ import annotations

import dataclasses
import re
import sys
import warnings
from pathlib import Path

import pandas as pd
import pytest

from gprl.data import Transitions, collect_transitions
from gprl.envs.mountain_car import MountainCarPhysics

SMALL = {"n_transitions": 300, "episode_length": 100}


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_save_and_load_round_trip_values_dtypes_and_metadata(tmp_path: Path, suffix: str) -> None:
    data = collect_transitions(MountainCarPhysics(force_scale=5.0), seed=0, **SMALL)
    data = dataclasses.replace(data, history=4)
    path = data.save(tmp_path / f"data{suffix}")
    loaded = Transitions.load(path)
    assert loaded == data and loaded.env_kwargs["force_scale"] == 5.0
    pd.testing.assert_frame_equal(loaded.frame, data.frame, check_exact=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [f"data{suffix}"] + (["data.csv.meta.json"] if suffix == ".csv" else [])
    )


@pytest.mark.parametrize("action", ["save", "load"])
def test_unsupported_suffix_is_named(
    tmp_path: Path, tiny_transitions: Transitions, action: str
) -> None:
    path = tmp_path / "data.txt"
    path.write_text("x")
    with pytest.raises(ValueError, match=re.escape("unsupported transitions file suffix '.txt'")):
        tiny_transitions.save(path) if action == "save" else Transitions.load(path)


def test_csv_without_sidecar_infers_names_and_warns_about_bounds(
    tmp_path: Path, tiny_frame: pd.DataFrame
) -> None:
    path = tmp_path / "user.csv"
    tiny_frame.to_csv(path, index=False)
    with pytest.warns(UserWarning, match="action bounds were not given"):
        data = Transitions.load(path)
    assert (
        data.state_names == ("x", "x_dot")
        and data.action_low == (-1.0,)
        and data.action_high == (1.0,)
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Transitions.load(path, action_low=[-2.0], action_high=[2.0], history=2)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_empty_file_is_reported(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match=re.escape(f"transitions file {path} is empty")):
        Transitions.load(path)


def test_header_without_rows_is_reported(tmp_path: Path, tiny_frame: pd.DataFrame) -> None:
    path = tmp_path / "header.csv"
    tiny_frame.iloc[:0].to_csv(path, index=False)
    with pytest.raises(ValueError, match="transitions table has no rows"):
        Transitions.load(path, action_low=[-1.0], action_high=[1.0])


def test_load_names_the_file_column_and_row_of_a_missing_value(
    tmp_path: Path, tiny_frame: pd.DataFrame
) -> None:
    path = tmp_path / "gap.csv"
    tiny_frame.assign(state_x_dot=tiny_frame["state_x_dot"].where(tiny_frame.index != 4)).to_csv(
        path, index=False
    )
    with pytest.raises(
        ValueError,
        match=re.escape(
            f"{path}: column 'state_x_dot' has a missing or non-finite value (nan) in row 4"
        ),
    ):
        Transitions.load(path, action_low=[-1.0], action_high=[1.0])


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_loading_a_file_never_imports_the_benchmark_it_names(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, tiny_transitions: Transitions, suffix: str
) -> None:
    (tmp_path / "planted_gprl_module.py").write_text("raise RuntimeError('imported')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    named = dataclasses.replace(tiny_transitions, benchmark="planted_gprl_module:Zen-v0")
    loaded = Transitions.load(named.save(tmp_path / f"data{suffix}"))
    assert loaded.benchmark == "planted_gprl_module:Zen-v0"
    assert "planted_gprl_module" not in sys.modules
