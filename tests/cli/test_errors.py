"""The command line's one error path, and the size limits a file cannot get past.

Every failure is one line on stderr: bad input exits 2 naming the file and key; a defect
exits 1 and shows its traceback only with ``-v``. A small file asking for huge sizes is
refused at once, naming the limit and the variable that raises it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from gprl.cli import commands
from gprl.cli.main import main

FRONT = Path(__file__).resolve().parents[2] / "results/cart-pole/run-seed0/front.json"


def bad_front(tmp_path: Path, change) -> Path:
    document = json.loads(FRONT.read_text())
    change(document)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(document))
    return path


def one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(history=10**6), "history asks for 1,000,000 lags, more than the limit of 1,000 (raise it with GPRL_MAX_HISTORY=N)"),
    (lambda d: d.update(variables=[f"v{i}" for i in range(200_000)]), "variables asks for 200,000 variables"),
    (lambda d: d["entries"][0].update(complexity=10**400), "entries[0].complexity must be a finite number"),
    (lambda d: d["entries"][0].update(expressions=["(" * 5000 + "theta" + ")" * 5000]), "nested deeper than 100 levels"),
    (lambda d: d.update(entries=d["entries"] * 5000), "entries asks for 25,000 entries"),
])
def test_a_small_file_asking_for_huge_sizes_is_refused_at_once(tmp_path, capsys, change, message) -> None:
    path = bad_front(tmp_path, change)
    started = time.perf_counter()
    assert main(["evaluate", str(path), "--n-start-states", "2", "--no-progress"]) == 2
    assert time.perf_counter() - started < 20
    err = one_line_error(capsys)
    assert err.startswith(f"gprl evaluate: error: front file '{path}'") and message in err


def test_a_limit_can_be_raised_for_a_real_need(tmp_path, capsys, monkeypatch) -> None:
    path = bad_front(tmp_path, lambda d: d.update(variables=[f"v{i}" for i in range(1200)],
                                                 normalization=None, entries=[]))
    assert main(["evaluate", str(path), "--no-progress"]) == 2
    assert "GPRL_MAX_VARIABLES" in one_line_error(capsys)
    monkeypatch.setenv("GPRL_MAX_VARIABLES", "2000")
    from gprl import load_front

    assert load_front(path).variables[-1] == "v1199"


def test_operating_system_errors_are_one_line_with_the_path(tmp_path, capsys) -> None:
    (tmp_path / "data.csv").mkdir()
    assert main(["fit", str(tmp_path / "data.csv"), "--no-progress"]) == 2
    err = one_line_error(capsys)
    assert "Is a directory" in err and str(tmp_path / "data.csv") in err
    # a directory given to evaluate is read as a run directory, and one that is none is named
    assert main(["evaluate", str(tmp_path / "data.csv"), "--no-progress"]) == 2
    err = one_line_error(capsys)
    assert "holds no config.json; is it a gprl run directory?" in err and str(tmp_path / "data.csv") in err


def test_a_defect_is_one_line_and_its_traceback_shows_only_with_verbose(monkeypatch, capsys) -> None:
    def broken(arguments):
        raise AttributeError("'NoneType' object has no attribute 'frame'")

    monkeypatch.setattr(commands, "evaluate", broken)
    assert main(["evaluate", "front.json"]) == 1
    err = one_line_error(capsys)
    assert err == ("gprl evaluate: internal error: AttributeError: 'NoneType' object has no attribute 'frame' "
                   "(run with -v for the traceback, and please report it)")
    assert main(["-v", "evaluate", "front.json"]) == 1
    assert "Traceback (most recent call last)" in capsys.readouterr().err


def test_a_long_message_is_cut_to_one_short_line(monkeypatch, capsys) -> None:
    def verbose_failure(arguments):
        raise ValueError("bad value " + "x" * 10_000 + "\nsecond line")

    monkeypatch.setattr(commands, "evaluate", verbose_failure)
    assert main(["evaluate", "front.json"]) == 2
    err = one_line_error(capsys)
    assert len(err) < 500 and " ... " in err and err.endswith("second line")


def test_silent_wrong_results_are_now_errors(tmp_path, capsys) -> None:
    """A front read against the wrong variable order, a model of other data, a model format
    from the future: each was silently misread before."""
    document = json.loads(FRONT.read_text())
    document["variables"], document["normalization"] = document["variables"][::-1], None
    reversed_front = tmp_path / "reversed.json"
    reversed_front.write_text(json.dumps(document))
    assert main(["evaluate", str(reversed_front), "--n-start-states", "2", "--no-progress"]) == 2
    assert "observes (theta, theta_dot, rho, rho_dot) in this order" in one_line_error(capsys)

    from gprl.models import load_model

    from gprl import MLPWorldModel, collect_transitions

    model_dir = tmp_path / "model"

    data = collect_transitions("gprl/MountainCar-v0", 600, seed=0, progress=False)
    MLPWorldModel(seed=0, max_epochs=1, progress=False).fit(data).save(model_dir)
    assert main(["run", "cart-pole", "--scale", "smoke", "--model", str(model_dir), "--out", str(tmp_path / "run"),
                 "--no-progress"]) == 2
    assert "was trained on state_names (rho, rho_dot) but the data has (theta, theta_dot, rho, rho_dot)" in \
        one_line_error(capsys)
    metadata = json.loads((model_dir / "model.json").read_text())
    (model_dir / "model.json").write_text(json.dumps({**metadata, "format_version": 7}))
    with pytest.raises(ValueError, match="written by a newer gprl \\(model format 7; this gprl reads up to 1\\)"):
        load_model(model_dir)
    (model_dir / "model.json").write_text(json.dumps(metadata))
    (model_dir / "weights.pt").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(ValueError, match="weights.pt is not a readable weights file"):
        load_model(model_dir)


def test_non_finite_models_are_refused_before_they_are_saved_or_searched(tmp_path, capsys) -> None:
    import dataclasses

    import torch

    import gprl

    data = gprl.collect_transitions("gprl/MountainCar-v0", 600, seed=0, progress=False)
    frame = data.frame.copy()
    for column in [c for c in frame.columns if c.startswith(("state_", "next_state_"))]:
        frame[column] = frame[column] * 1e300
    dataclasses.replace(data, frame=frame).save(tmp_path / "huge.parquet")
    assert main(["fit", str(tmp_path / "huge.parquet"), "--max-epochs", "2", "--out", str(tmp_path / "m"),
                 "--no-progress"]) == 2
    assert "predicts NaN or infinity for rho, rho_dot" in one_line_error(capsys)
    assert not (tmp_path / "m").exists()

    model = gprl.MLPWorldModel(seed=0, max_epochs=1, progress=False).fit(data)
    with torch.no_grad():
        for weight in model.dynamics_.weights:
            weight.fill_(float("nan"))
    model._build_kernels()
    with pytest.raises(ValueError, match="every one of the 10 policies of the first population produced NaN"):
        gprl.GPRL(population_size=10, n_generations=1, n_start_states=5, progress=False).fit(model, data)


@pytest.mark.parametrize("key, value, limit", [("n_substeps", 10**7, "GPRL_MAX_SUBSTEPS"),
                                               ("horizon", 10**9, "GPRL_MAX_HORIZON")])
def test_a_sidecar_asking_for_huge_physics_is_refused_when_read(tmp_path, capsys, key, value, limit) -> None:
    import gprl
    from gprl.data.io import sidecar_path

    path = gprl.collect_transitions("gprl/MountainCar-v0", 300, seed=0, progress=False).save(tmp_path / "d.csv")
    sidecar = sidecar_path(path)
    document = json.loads(sidecar.read_text())
    document["env_kwargs"][key] = value
    sidecar.write_text(json.dumps(document))
    started = time.perf_counter()
    assert main(["fit", str(path), "--max-epochs", "1", "--out", str(tmp_path / "m"), "--no-progress"]) == 2
    err = one_line_error(capsys)
    assert err.startswith(f"gprl fit: error: {path}: env_kwargs: {key} is ") and limit in err
    assert time.perf_counter() - started < 10 and not (tmp_path / "m").exists()


def test_a_model_json_asking_for_a_huge_net_is_refused_before_anything_is_allocated(tmp_path, capsys) -> None:
    import gprl

    data = gprl.collect_transitions("gprl/MountainCar-v0", 600, seed=0, progress=False)
    model_dir = tmp_path / "model"
    gprl.MLPWorldModel(seed=0, max_epochs=1, progress=False).fit(data).save(model_dir)
    metadata = json.loads((model_dir / "model.json").read_text())
    for sizes, message in (([10**9], "expected (2, 1000000000, 3)"), ([10] * 100_000, "saved dynamics layer 3")):
        (model_dir / "model.json").write_text(json.dumps({**metadata, "parameters": {
            **metadata["parameters"], "hidden_sizes": sizes}}))
        out = tmp_path / f"run-{len(sizes)}"
        started = time.perf_counter()
        assert main(["run", "mountain-car", "--scale", "smoke", "--model", str(model_dir), "--out", str(out),
                     "--no-progress"]) == 2
        err = one_line_error(capsys)
        assert err.startswith(f"gprl run: error: {model_dir}: ") and message in err and "do not belong together" in err
        assert time.perf_counter() - started < 10
        assert not (out / "config.json").exists()  # a bad input leaves no run behind: the same --out works next
