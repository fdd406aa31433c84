"""gprl evaluate RUN_DIR: a run's front scored while it goes on, from its latest checkpoint."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest

from gprl.cli.main import main
from gprl.cli.unfinished import run_front


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    assert main(["run", "mountain-car", "--scale", "smoke", "--world-model", "true-dynamics", "--out", str(out),
                 "--population-size", "40",
                 "--n-generations", "3", "--n-start-states", "20", "--n-eval-start-states", "30", "--no-progress"]) == 0
    return out


def test_the_checkpoints_front_is_the_front_the_run_ends_with_and_scores_the_same(finished_run, tmp_path, capsys):
    unfinished = tmp_path / "unfinished"
    shutil.copytree(finished_run, unfinished)
    for name in ("front.json", "front_real.csv", "zero_action_real.csv", "reference_real.csv"):
        (unfinished / name).unlink()  # a run of 8 generations, at its checkpoint of generation 3
    config = json.loads((unfinished / "config.json").read_text())
    (unfinished / "config.json").write_text(json.dumps({**config, "n_generations": 8}))
    before = sorted(path.name for path in unfinished.iterdir())

    current = run_front(unfinished)
    assert not current.finished and (current.generation, current.n_generations) == (3, 8)
    ended = run_front(finished_run)
    assert ended.finished and len(ended.front) >= 2
    pd.testing.assert_frame_equal(current.front.to_frame(), ended.front.to_frame())
    capsys.readouterr()
    assert main(["evaluate", str(unfinished), "-o", str(tmp_path / "scores.csv"), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "front of the latest checkpoint, generation 3 of 8" in printed and "bang-bang" in printed
    columns = ["complexity", "real_return", "start_states"]
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "scores.csv")[columns],
                                  pd.read_csv(finished_run / "front_real.csv")[columns])
    assert sorted(path.name for path in unfinished.iterdir()) == before  # nothing written in the run


def test_the_experiments_baselines_are_listed_where_they_were_scored_on_the_runs_starts(finished_run, tmp_path,
                                                                                        capsys):
    run = tmp_path / "run-seed0"
    shutil.copytree(finished_run, run)
    baselines = tmp_path / "baselines"
    baselines.mkdir()
    shutil.copy(run / "config.json", baselines / "config.json")
    record = {"model_return": -30.5, "complexity": 1681, "real": [{"start_states": "data", "real_return": -29.25}]}
    (baselines / "nn_policy.json").write_text(json.dumps(record))
    (baselines / "sr_summary.json").write_text(json.dumps({"best_real": {"initial": -31.5}}))
    assert main(["evaluate", str(run), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "NN policy baseline: -29.25 (data starts) (model -30.5, complexity 1681)" in printed
    assert "symbolic regression baseline, best of its front: -31.5 (initial starts)" in printed
    config = json.loads((baselines / "config.json").read_text())
    (baselines / "config.json").write_text(json.dumps({**config, "eval_seed": 5}))
    assert main(["evaluate", str(run), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "scored on other real start states; not compared" in printed and "NN policy baseline" not in printed


def test_a_run_directory_is_scored_on_its_own_settings_only(finished_run, capsys):
    assert main(["evaluate", str(finished_run), "--seed", "4"]) == 2
    assert "--seed: a run directory is scored on its own" in capsys.readouterr().err
    assert main(["evaluate", str(finished_run), "-o", str(finished_run / "front_real.csv")]) == 2
    assert "inside the run directory" in capsys.readouterr().err
    assert main(["evaluate", str(finished_run.parent)]) == 2
    assert "holds no config.json" in capsys.readouterr().err
