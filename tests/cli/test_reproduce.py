"""gprl reproduce: runs on one shared model, both baselines, the report; killed and resumed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from gprl.cli.main import main
from gprl.cli.report import unfinished_lines
from gprl.settings import ExperimentSettings


def test_reproduce_runs_everything_and_a_killed_run_resumes_to_the_same_results(tmp_path, capsys):
    out = tmp_path / "results"
    arguments = ["reproduce", "mountain-car", "--scale", "smoke", "--runs", "2", "--out", str(out), "--no-progress"]
    assert main([*arguments, "--workers", "2", "--vary-model"]) == 0
    directory = out / "mountain-car"
    report = (out / "REPORT.md").read_text()
    for name in ("fig_model_fronts.png", "fig_sr_regression.png", "fig_real_fronts.png", "policies.md",
                 "model_fronts.csv", "real_fronts.csv"):
        assert (directory / name).is_file(), name
        if name.endswith(".png"):
            assert f"mountain-car/{name}" in report
    assert "| NN policy, complexity of its equation | 1681 | 1581 |" in report
    assert "| `/` | 2 |" in report and "| selection | tournament (size 3) |" in report  # Tables 1 and 2
    assert "| complexities where GPRL's squashed median matches or beats the NN policy (initial) |" in report
    # every run and both baselines used the one shared model
    shared = (directory / "shared" / "model" / "weights.pt").read_bytes()
    for run in ("run-seed0", "run-seed1", "baselines"):
        assert (directory / run / "model" / "weights.pt").read_bytes() == shared
    assert "Varying the model too (2 runs" in report  # reported separately ...
    own = (directory / "own-model-seed1" / "model" / "weights.pt").read_bytes()
    assert own != shared  # ... on their own models
    front = (directory / "run-seed1" / "front.json").read_text()
    real = pd.read_csv(directory / "real_fronts.csv")
    # all runs are scored on the same real starts (the bang-bang controller's returns show it)
    references = [pd.read_csv(directory / run / "reference_real.csv") for run in ("run-seed0", "run-seed1")]
    pd.testing.assert_frame_equal(*references)

    # "kill" run 1 after its last checkpoint: its results are gone, the checkpoint is there
    for name in ("front.json", "front_real.csv", "history.csv", "zero_action_real.csv"):
        (directory / "run-seed1" / name).unlink()
    (directory / "fig_real_fronts.png").unlink()
    settings = ExperimentSettings.from_dict(json.loads((directory / "shared" / "config.json").read_text()))
    n = settings.n_generations
    unfinished = [line for line in unfinished_lines(directory, settings) if "run-seed" in line]
    assert len(unfinished) == 1 and unfinished[0].startswith(f"| run-seed1 | {n} of {n} | ")  # the report says so
    assert unfinished[0].endswith("| 0.0 h |")  # nothing left to run but the evaluation
    capsys.readouterr()
    assert main(arguments) == 0
    assert unfinished_lines(directory, settings) == []
    assert (directory / "run-seed1" / "front.json").read_text() == front
    pd.testing.assert_frame_equal(pd.read_csv(directory / "real_fronts.csv"), real)
    assert (directory / "fig_real_fronts.png").is_file()
    assert "NN policy baseline" not in capsys.readouterr().out  # finished baselines are not trained again
    assert json.loads((directory / "timing.json").read_text())["smoke"] > 0

    # killed while it evaluated the reference policies (front_real.csv written, the rest not):
    # not finished, so resumed, and only the evaluation runs again
    references = pd.read_csv(directory / "run-seed1" / "reference_real.csv")
    for name in ("zero_action_real.csv", "reference_real.csv"):
        (directory / "run-seed1" / name).unlink()
    assert main(arguments) == 0
    pd.testing.assert_frame_equal(pd.read_csv(directory / "run-seed1" / "reference_real.csv"), references)
    assert (directory / "run-seed1" / "front.json").read_text() == front

    # a fresh clone of committed paper-scale results: the shared data and model, the unfinished
    # run's settings, input digests and checkpoint, but not the run's own copies of data and model
    for name in ("front.json", "front_real.csv", "history.csv", "zero_action_real.csv", "data.parquet"):
        (directory / "run-seed1" / name).unlink()
    shutil.rmtree(directory / "run-seed1" / "model")
    assert main(arguments) == 0
    assert (directory / "run-seed1" / "front.json").read_text() == front

    # a clone whose shared data were too large to commit: collected again, the same bit for bit
    data = (directory / "shared" / "data.parquet").read_bytes()
    (directory / "shared" / "data.parquet").unlink()
    for name in ("front.json", "front_real.csv", "history.csv", "zero_action_real.csv"):
        (directory / "run-seed1" / name).unlink()
    assert main(arguments) == 0
    assert (directory / "shared" / "data.parquet").read_bytes() == data
    assert (directory / "run-seed1" / "front.json").read_text() == front

    # results of a gprl that scored each run on its own seed's real starts, committed without
    # checkpoints: scored again on the shared ones, the search kept
    config = json.loads((directory / "run-seed1" / "config.json").read_text())
    (directory / "run-seed1" / "config.json").write_text(json.dumps({**config, "eval_seed": None}))
    (directory / "run-seed1" / "checkpoint.json").unlink()
    (directory / "run-seed1" / "reference_real.csv").write_text("policy,start_states,real_return\n")
    assert main(arguments) == 0
    pd.testing.assert_frame_equal(*[pd.read_csv(directory / run / "reference_real.csv")
                                    for run in ("run-seed0", "run-seed1")])
    assert json.loads((directory / "run-seed1" / "config.json").read_text())["eval_seed"] == config["eval_seed"]
    assert (directory / "run-seed1" / "front.json").read_text() == front

    assert "## Where this reproduction differs from the paper" in report
    # a later reproduction of another benchmark keeps this one in the report
    from gprl.cli.report import write_report

    assert "## gprl/MountainCar-v0" in write_report(out, ["cart-pole"]).read_text()
    # a report of another experiment below this one is linked from it
    (out / "paper").mkdir()
    (out / "paper" / "REPORT.md").write_text("# paper scale")
    assert "[paper/REPORT.md](paper/REPORT.md)" in write_report(out).read_text()
    # a clone of the committed results has no shared data and model: the report is rebuilt all the same
    shutil.rmtree(directory / "shared")
    (out / "REPORT.md").unlink()
    assert main(["reproduce", "--report-only", "--out", str(out)]) == 0
    assert "## gprl/MountainCar-v0" in (out / "REPORT.md").read_text()
    assert main(["reproduce", "no-such-benchmark", "--out", str(out)]) == 2


def test_the_wall_time_of_a_failed_invocation_is_counted(tmp_path, monkeypatch):
    import pytest

    from gprl.cli import reproduce as module

    def fail(settings, shared, *, progress):
        shared.mkdir(parents=True)
        raise RuntimeError("the machine went away")

    monkeypatch.setattr(module, "prepare_shared", fail)
    with pytest.raises(RuntimeError, match="went away"):
        module.reproduce(["mountain-car"], scale="smoke", out=tmp_path)
    assert json.loads((tmp_path / "mountain-car" / "timing.json").read_text())["smoke"] > 0


def test_with_several_workers_the_baselines_run_beside_the_first_run_not_after_the_last():
    from gprl.cli.reproduce import schedule

    runs = [("run", seed) for seed in range(3)]
    baselines = ("baselines", None)
    assert schedule(runs, baselines, 2) == [runs[0], baselines, runs[1], runs[2]]
    assert schedule(runs, baselines, 1) == [*runs, baselines]
    assert schedule([], baselines, 2) == [baselines]
    assert schedule(runs, None, 2) == runs  # finished baselines are not scheduled


def test_the_levels_where_gprl_matches_the_nn_policy_read_as_ranges_of_front_levels():
    from gprl.cli.report import _levels_at_most

    medians = pd.DataFrame({"complexity": [1, 3, 5, 7, 9, 11], "median": [30.0, 29.0, 28.5, 28.0, 27.9, 29.5]})
    assert _levels_at_most(medians, 28.0) == "7–9"
    assert _levels_at_most(medians, 29.0) == "3–9"
    assert _levels_at_most(medians, 30.0) == "1–11"
    assert _levels_at_most(medians, 20.0) == "none"
    assert _levels_at_most(medians.assign(median=[1.0, 5.0, 1.0, 5.0, 5.0, 1.0]), 2.0) == "1, 5, 11"


def test_the_levels_where_gprl_beats_sr_compare_squashed_fronts_at_every_level_of_either():
    from gprl.cli.report import _levels_where_better

    gprl = pd.DataFrame({"complexity": [1, 5, 9], "median": [30.0, 29.0, 28.0]})
    sr = pd.DataFrame({"complexity": [1, 3, 7, 11], "median": [31.0, 28.5, 28.2, 27.5]})
    # level 1: 30 < 31; 3: 30 vs 28.5; 5: 29 vs 28.5; 7: 29 vs 28.2; 9: 28 < 28.2; 11: 28 vs 27.5
    assert _levels_where_better(gprl, sr) == "1, 9"
    assert _levels_where_better(gprl, sr.assign(median=40.0)) == "1–11"
    assert _levels_where_better(gprl, sr.assign(median=0.0)) == "none"


def test_before_any_run_finishes_the_report_shows_the_trained_nn_policy_against_the_paper(tmp_path):
    from gprl.cli.report import benchmark_section

    directory = tmp_path / "cart-pole"
    (directory / "baselines").mkdir(parents=True)
    shutil.copy(Path(__file__).parents[2] / "results/paper/cart-pole/shared/config.json", directory / "baselines" / "config.json")
    nn = {"model_return": -28.83, "complexity": 2481,
          "real": [{"start_states": "initial", "real_return": -6.75}, {"start_states": "data", "real_return": -29.45}]}
    (directory / "baselines" / "nn_policy.json").write_text(json.dumps(nn))
    section = benchmark_section(directory)
    assert "No finished run yet." in section
    assert "| NN policy, model penalty | 28.83 | 27.1 |" in section  # ours beside the paper's
    assert "| NN policy, complexity of its equation | 2481 | 2471 |" in section
    assert "| real penalty, data starts: NN policy | 29.45 | — |" in section
    # the model error measured on an unfinished run's checkpoint, beside the NN policy's
    policies = [{"method": "NN", "complexity": 2481, "gap": 0.07}, {"method": "GPRL", "complexity": 13, "gap": 0.08}]
    (directory / "model_exploitation.json").write_text(json.dumps(
        {"run": "cart-pole/run-seed0", "policies": policies, "gprl_finished": False, "gprl_generation": 40}))
    section = benchmark_section(directory)
    assert "NN policy | +0.07 | — |" in section and "(the unfinished run at generation 40) | +0.08 | — |" in section
    (directory / "model_exploitation.json").unlink()
    (directory / "baselines" / "nn_policy.json").unlink()
    assert "NN policy" not in benchmark_section(directory)


def test_an_unfinished_search_reports_its_time_left_at_the_pace_of_its_last_generations(tmp_path, monkeypatch):
    from gprl.cli import report

    settings = ExperimentSettings.from_dict(json.loads(
        (Path(__file__).parents[2] / "results/paper/cart-pole/shared/config.json").read_text()))
    (tmp_path / "run-seed0").mkdir()
    (tmp_path / "run-seed0" / "checkpoint.json").write_text("{}")
    slow_start = [{"seconds": 100.0, "best_fitness": -30.0, "best_complexity": 9.0}] * 50
    recent = [{"seconds": 9.0, "best_fitness": -28.9, "best_complexity": 65.0}] * report.RECENT_GENERATIONS
    recent[5] = {**recent[5], "seconds": 600.0}  # a generation that spanned a pause of ten minutes
    state = {"generation": 200, "seconds_elapsed": 7200.0, "records": slow_start + recent}
    monkeypatch.setattr(report, "read_checkpoint", lambda path: state)
    [row] = [line for line in report.unfinished_lines(tmp_path, settings) if "run-seed0" in line]
    # 800 generations to go at the last generations' 9 s, not at the slow start's pace nor the pause's
    assert row == "| run-seed0 | 200 of 1,000 | 28.9 (complexity 65) | 2.0 h | 2.0 h |"


def test_the_ibs_sr_searches_not_begun_yet_are_listed_beside_the_one_under_way(tmp_path, monkeypatch):
    from gprl.cli import report

    settings = ExperimentSettings.read(Path(__file__).parents[2] / "results/paper/industrial-benchmark/shared")
    checkpoints = tmp_path / "baselines" / "sr_checkpoints"
    checkpoints.mkdir(parents=True)
    (checkpoints / "delta_v.json").write_text("{}")
    (checkpoints / "delta_v.cache.json").write_text("{}")
    state = {"generation": 100, "seconds_elapsed": 1800.0,
             "records": [{"seconds": 12.0, "best_fitness": -0.33, "best_complexity": 85.0}] * 20}
    monkeypatch.setattr(report, "read_checkpoint", lambda path: state)
    rows = [line for line in report.unfinished_lines(tmp_path, settings) if "SR baseline" in line]
    assert rows == ["| SR baseline, action `delta_v` | 100 of 1,000 | 0.33 (complexity 85) | 0.5 h | 3.0 h |",
                    "| SR baseline, action `delta_g` | not started | | | |",
                    "| SR baseline, action `delta_h` | not started | | | |"]


def _sigterm_is_default() -> bool:
    import signal

    return signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_sigterm_unwinds_reproduce_like_ctrl_c_so_its_wall_time_is_counted(tmp_path, monkeypatch, capsys):
    import os
    import signal

    import pytest

    from gprl.cli import reproduce as module

    if not _sigterm_is_default():
        pytest.skip("another SIGTERM handler is installed: the signal would not reach gprl's")

    def killed(settings, shared, *, progress):
        shared.mkdir(parents=True)
        os.kill(os.getpid(), signal.SIGTERM)  # a batch scheduler's time limit, say
        raise AssertionError("SIGTERM did not interrupt")

    monkeypatch.setattr(module, "prepare_shared", killed)
    assert main(["reproduce", "mountain-car", "--scale", "smoke", "--out", str(tmp_path)]) == 143
    assert "terminated (SIGTERM)" in capsys.readouterr().err
    assert json.loads((tmp_path / "mountain-car" / "timing.json").read_text())["smoke"] > 0
    assert _sigterm_is_default()  # restored for whoever called main in-process


def test_an_interrupted_pool_stops_its_searches_instead_of_waiting_for_them(tmp_path):
    import os
    import signal
    import threading
    import time

    import pytest

    from gprl.cli.errors import Terminated, sigterm_as_interrupt
    from gprl.cli.reproduce import _map

    if not _sigterm_is_default():
        pytest.skip("another SIGTERM handler is installed: the signal would not reach gprl's")
    hours = [(time.sleep, 3600.0), (time.sleep, 3600.0)]  # two searches that would run for an hour
    timer = threading.Timer(3.0, os.kill, (os.getpid(), signal.SIGTERM))
    started = time.perf_counter()
    with sigterm_as_interrupt(), pytest.raises(Terminated):
        timer.start()
        _map(hours, workers=2)
    assert time.perf_counter() - started < 60
    import multiprocessing

    assert not multiprocessing.active_children()  # stopped and reaped: none is left running


def test_the_report_warns_where_runs_were_scored_on_their_own_real_starts(tmp_path):
    from gprl.cli.report import _mixed_starts_lines

    shared = ExperimentSettings(benchmark="gprl/CartPole-v0", seed=0)
    runs = []
    for seed, eval_seed in ((0, None), (1, None), (2, shared.evaluation_seed())):
        run = tmp_path / f"run-seed{seed}"
        run.mkdir()
        (run / "config.json").write_text(json.dumps(shared.replace(seed=seed, eval_seed=eval_seed).to_dict()))
        runs.append(run)
    lines = _mixed_starts_lines(runs, shared)
    assert lines[0].startswith("1 of these runs (run-seed1) were scored on their own seeds' real start states")
    assert _mixed_starts_lines([runs[0], runs[2]], shared) == []


def test_the_floor_that_failed_start_states_impose_is_read_where_there_is_one(tmp_path):
    from gprl.cli.report import _floors

    (tmp_path / "reference_real.csv").write_text(
        "policy,start_states,real_return,real_return_quality,success_rate\n"
        "zero action,data,-30.8,-30.9,0.0\n"
        "floor (no policy does better),data,-27.56,,\n"
        "floor (no policy does better),initial,0.0,,\n")
    assert _floors(tmp_path) == {"data": 27.56}  # no floor where no start has failed (mountain car, initial)
    assert _floors(tmp_path / "missing") == {}


def test_the_model_error_each_policy_meets_is_reported_per_method_from_the_paper_complexity_on(tmp_path):
    from gprl.cli.report import _exploitation_rows

    assert _exploitation_rows(tmp_path, 13) == []  # not measured: no rows
    policies = [{"method": "NN", "complexity": 2481, "gap": 0.07},
                {"method": "GPRL", "complexity": 5, "gap": 5.0},  # below complexity 13: left out
                {"method": "GPRL", "complexity": 13, "gap": 0.08}, {"method": "GPRL", "complexity": 20, "gap": 0.10},
                {"method": "SR", "complexity": 15, "gap": -0.01}]
    (tmp_path / "model_exploitation.json").write_text(json.dumps({"run": "cart-pole/run-seed0", "policies": policies}))
    rows = _exploitation_rows(tmp_path, 13)
    assert len(rows) == 3 and all("training starts of run-seed0" in row for row in rows)
    assert rows[0].endswith("NN policy | +0.07 | — |")
    assert rows[1].endswith("GPRL, median from complexity 13 | +0.09 | — |")
    assert rows[2].endswith("SR, median from complexity 13 | -0.01 | — |")
    # the IB: measured from the held-out branch points, on an unfinished run's latest checkpoint
    ib = {"run": "industrial-benchmark/run-seed0", "policies": policies[:3], "gprl_finished": False,
          "gprl_generation": 225, "starts_label": "held-out real IB branch points"}
    (tmp_path / "model_exploitation.json").write_text(json.dumps(ib))
    nn, gprl = _exploitation_rows(tmp_path, 13)
    assert "on held-out real IB branch points (the model's error" in nn
    assert gprl.endswith("GPRL, median from complexity 13 (the unfinished run at generation 225) | +0.08 | — |")


def test_on_the_true_dynamics_every_policy_meets_no_model_error_on_its_own_training_starts(tmp_path, monkeypatch):
    """benchmarks/model_exploitation.py scores each policy on exactly the start states of its
    model return: with the plant itself as the world model, real and model penalties agree."""
    import importlib.util

    from gprl.cli import reproduce as module

    settings = module._settings
    monkeypatch.setattr(module, "_settings",
                        lambda benchmark, scale: settings(benchmark, scale).replace(world_model="true-dynamics"))
    module.reproduce(["mountain-car"], scale="smoke", n_runs=1, out=tmp_path, progress=False)
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "model_exploitation.py"
    spec = importlib.util.spec_from_file_location("model_exploitation", path)
    exploitation = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(exploitation)
    record = exploitation.score(tmp_path / "mountain-car")
    methods = {row["method"] for row in record["policies"]}
    assert {"NN", "GPRL", "SR"} <= methods
    for row in record["policies"]:
        assert abs(row["gap"]) < 1e-6, row


def test_the_true_dynamics_take_the_data_s_plant_and_refuse_data_of_another():
    import dataclasses

    import pytest

    from gprl.cli.run import world_model_options
    from gprl.data import collect_transitions

    data = collect_transitions("cart-pole", 50, seed=0, progress=False)
    options = world_model_options("true-dynamics", data, {}, progress=False)
    assert options["benchmark"] == "gprl/CartPole-v0" and options["force_scale"] == data.env_kwargs["force_scale"]
    own = dataclasses.replace(data, benchmark=None, env_kwargs={})  # a user's plant: no physics to step
    with pytest.raises(ValueError, match="--world-model mlp"):
        world_model_options("true-dynamics", own, {}, progress=False)


def test_a_failed_worker_is_reported_when_it_fails_and_raised_once_the_others_end(caplog):
    """Paper-scale searches run for hours: a baseline that fails at once must not wait for them
    to be reported."""
    import time

    from gprl.cli.reproduce import _map

    tasks = [(time.sleep, 4.0), (int, "not a number")]  # a long search, then a job that fails at once
    with caplog.at_level("INFO", logger="gprl.cli.reproduce"), pytest.raises(ValueError, match="not a number"):
        _map(tasks, workers=2)
    messages = [record.getMessage() for record in caplog.records]
    failed = [index for index, message in enumerate(messages) if "failed" in message]
    done = [index for index, message in enumerate(messages) if message.startswith("done:")]
    assert len(failed) == 1 and "invalid literal" in messages[failed[0]]
    assert len(done) == 1 and failed[0] < done[0]  # reported before the long task ended, which was left to finish
