"""The command line: collect, fit, run, evaluate; errors end with a message and exit code 2."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import gprl
from gprl.cli.main import main


def test_collect_writes_a_loadable_file_and_reports_it(tmp_path, capsys):
    out = tmp_path / "mc.csv"
    assert main(["collect", "mountain-car", "-n", "500", "--out", str(out)]) == 0
    assert "collected 500 transitions" in capsys.readouterr().out
    assert len(gprl.Transitions.load(out)) == 500


def test_unknown_benchmark_exits_with_a_suggestion(capsys):
    assert main(["collect", "mountain-cat"]) == 2
    assert "mountain-car" in capsys.readouterr().err


def test_fit_prints_generalisation_and_open_loop_errors(tmp_path, capsys):
    data = tmp_path / "cp.parquet"
    gprl.collect_transitions("cart-pole", 3000, seed=0).save(data)
    assert main(["fit", str(data), "--max-epochs", "30", "--rollout-steps", "20"]) == 0
    out = capsys.readouterr().out
    assert "relative_rmse" in out and "20-step open-loop rollout error" in out
    assert (tmp_path / "cp-model").is_dir()


def test_fit_on_industrial_benchmark_data_reports_the_policy_ranking_against_the_real_plant(tmp_path, capsys):
    data = tmp_path / "ib.parquet"
    gprl.collect_transitions("industrial-benchmark", 2000, seed=0, episode_length=200).save(data)
    assert main(["fit", str(data), "--max-epochs", "1", "--agreement-starts", "2", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "policy ranking against the real IB (34 policies, 2 branch points" in out
    assert "Spearman rank correlation" in out and "100-step open-loop RMSE: c" in out


def test_fit_refuses_a_broken_file_naming_the_column(tmp_path, capsys):
    data = tmp_path / "bad.csv"
    gprl.collect_transitions("mountain-car", 300, seed=0).save(data)
    text = data.read_text().splitlines()
    text[5] = text[5].replace(text[5].split(",")[2], "nan", 1)
    data.write_text("\n".join(text) + "\n")
    assert main(["fit", str(data)]) == 2
    assert "state_rho" in capsys.readouterr().err


@pytest.mark.slow
def test_run_writes_the_run_directory_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    arguments = ["run", "mountain-car", "--scale", "smoke", "--out", str(out), "--population-size", "12",
                 "--n-generations", "2", "--n-start-states", "20", "--n-eval-start-states", "100", "--no-progress"]
    assert main(arguments) == 0
    summary = capsys.readouterr().out
    assert "Pareto front" in summary and "real_return" in summary
    assert "saturated LQR" not in summary and "bang-bang: " in summary and "GPRL median 41.8 from complexity 5" in summary
    for name in ("config.json", "data.parquet", "model", "checkpoint.json", "history.csv", "front.json", "front_real.csv",
                 "zero_action_real.csv", "reference_real.csv"):
        assert (out / name).exists(), name
    front = gprl.load_front(out / "front.json")
    assert front.benchmark == "gprl/MountainCar-v0" and len(front) >= 1
    assert main(arguments) == 2  # a second run into the same directory must not overwrite it
    assert "--resume" in capsys.readouterr().err
    longer = [("4" if argument == "2" else argument) for argument in arguments]
    assert main([*longer, "--resume"]) == 0
    assert json.loads((out / "checkpoint.json").read_text())["generation"] == 4


@pytest.mark.slow
def test_evaluate_scores_a_front_file(tmp_path, capsys):
    out = tmp_path / "run"
    main(["run", "mountain-car", "--scale", "smoke", "--out", str(out), "--population-size", "12", "--n-generations",
          "1", "--n-start-states", "20", "--no-progress"])
    capsys.readouterr()
    assert main(["evaluate", str(out / "front.json"), "--n-start-states", "50", "--out", str(tmp_path / "s.csv")]) == 0
    assert "success_rate" in capsys.readouterr().out
    assert (tmp_path / "s.csv").is_file()


@pytest.mark.slow
def test_a_run_killed_mid_search_resumes_to_the_uninterrupted_front(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    options = ["--scale", "smoke", "--population-size", "16", "--n-generations", "8", "--n-start-states", "20",
               "--no-progress"]
    command = [sys.executable, "-m", "gprl.cli.main", "run", "mountain-car", *options]
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}
    subprocess.run([*command, "--out", str(tmp_path / "whole")], check=True, env=environment, capture_output=True)

    killed = tmp_path / "killed"
    process = subprocess.Popen([*command, "--out", str(killed)], env=environment,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    while not (killed / "checkpoint.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert (killed / "checkpoint.json").exists() and not (killed / "front.json").exists()
    subprocess.run([*command, "--out", str(killed), "--resume"], check=True, env=environment, capture_output=True)

    whole, resumed = gprl.load_front(tmp_path / "whole" / "front.json"), gprl.load_front(killed / "front.json")
    assert resumed == whole


def test_show_config_prints_the_resolved_settings_and_runs_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "cart-pole", "--scale", "paper", "--n-generations", "7", "--show-config"]) == 0
    settings = json.loads(capsys.readouterr().out)
    assert settings["benchmark"] == "gprl/CartPole-v0" and settings["population_size"] == 1000
    assert settings["n_generations"] == 7 and settings["start_states"] == "data"
    assert list(tmp_path.iterdir()) == []


def test_version_and_help_for_every_flag(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"gprl {gprl.__version__}"
    from gprl.cli.main import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    for name, command in commands.items():
        for action in command._actions:
            assert action.help, f"gprl {name} {action.option_strings or action.dest} has no help text"


def test_a_front_naming_a_module_never_imports_it(tmp_path, capsys, monkeypatch):
    planted = tmp_path / "helpers.py"
    planted.write_text("from pathlib import Path\nPath('pwned').write_text('!')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    document = {
        "format": "gprl-front/1", "benchmark": "helpers:Zen-v0", "variables": ["rho", "rho_dot"],
        "actions": ["force"], "action_low": [-1.0], "action_high": [1.0], "history": 0,
        "normalization": None, "protected_division_epsilon": 1e-6, "complexity_weights": {},
        "fitness": {}, "entries": [{"complexity": 1, "fitness": -50.0, "expressions": ["rho_dot"]}],
    }
    (tmp_path / "front.json").write_text(json.dumps(document))
    assert main(["evaluate", "front.json", "--n-start-states", "5", "--no-progress"]) == 2
    assert "never imports what a file names" in capsys.readouterr().err
    assert not (tmp_path / "pwned").exists()


def test_a_gymnasium_env_without_a_discount_is_refused_before_any_work(tmp_path, capsys):
    assert main(["run", "Pendulum-v1", "--scale", "smoke", "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    assert "--gamma" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_evaluate_refuses_to_write_the_scores_over_the_front(tmp_path, capsys):
    out = tmp_path / "run"
    main(["run", "mountain-car", "--scale", "smoke", "--out", str(out), "--no-progress"])
    capsys.readouterr()
    before = (out / "front.json").read_text()
    assert main(["evaluate", str(out / "front.json"), "-o", str(out / "front.json"), "--no-progress"]) == 2
    assert "is the front itself" in capsys.readouterr().err
    assert (out / "front.json").read_text() == before


@pytest.mark.slow
def test_any_gymnasium_env_end_to_end_collect_fit_run_evaluate(tmp_path, capsys):
    data, model, run = tmp_path / "pendulum.parquet", tmp_path / "pendulum-model", tmp_path / "run"
    assert main(["collect", "Pendulum-v1", "-n", "2000", "--state-names", "cos_theta,sin_theta,theta_dot",
                 "--action-names", "torque", "-o", str(data), "--no-progress"]) == 0
    assert main(["fit", str(data), "--max-epochs", "20", "--no-progress"]) == 0
    fitted = capsys.readouterr().out
    assert "reward" in fitted  # the reward is learned: gprl has no reward function for it
    assert main(["run", "Pendulum-v1", "--scale", "smoke", "--gamma", "0.98", "--data", str(data),
                 "--model", str(model), "--out", str(run), "--no-progress"]) == 0
    front = gprl.load_front(run / "front.json")
    assert front.benchmark == "Pendulum-v1" and front.variables == ("cos_theta", "sin_theta", "theta_dot")
    assert front.actions == ("torque",) and front.fitness_info["gamma"] == 0.98
    capsys.readouterr()
    assert main(["evaluate", str(run / "front.json"), "--n-start-states", "3", "--no-progress"]) == 0
    assert "real_return" in capsys.readouterr().out


def test_bench_quick_prints_one_json_record_per_measurement(capsys):
    assert main(["bench", "--quick", "--generations", "1", "--only", "model,generation,paper"]) == 0
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["record"] for r in records] == [
        "model_step", "kernel_backends", "generation", "balancing_population", "fitness_cache", "paper_generation",
        "paper_generation", "under_load",
    ]
    step, backends, generation, _, cache, cart_pole, mountain_car, load = records
    for paper in (cart_pole, mountain_car):  # the field names other tools read
        assert paper["seconds_per_generation"] > 0 and paper["speedup_vs_naive_deap"] > 1
        assert paper["evaluations_per_generation"] > 0 and paper["rows_per_generation"] > 0
        assert 0 < paper["flop_floor_seconds_per_generation"] < paper["model_seconds_per_generation"]
    assert [cart_pole["benchmark"], mountain_car["benchmark"]] == ["gprl/CartPole-v0", "gprl/MountainCar-v0"]
    assert load["idle_seconds"] > 0 and load["loaded_seconds"] > 0
    assert load["ratio"] == load["loaded_seconds"] / load["idle_seconds"]
    assert step["rows_per_second"] > 0 and 0 < step["fraction_of_matmul_peak"] < 1
    assert step["kernel_backend"] == backends["default_backend"] == "compiled"
    assert backends["compiled_seconds_per_step"] > 0 and backends["torch_seconds_per_step"] > 0
    assert generation["speedup_vs_naive_deap"] > 1 and 0 <= cache["hit_rate"] <= 1


def test_bench_ib_record_states_the_flop_floor_beside_the_generation_time(capsys):
    assert main(["bench", "--quick", "--only", "ib"]) == 0
    (record,) = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert record["record"] == "ib_paper_generation" and record["model"].startswith("RollingWorldModel")
    for field in ("seconds_per_generation", "evaluations_per_generation", "rows_per_generation"):
        assert record[field] > 0  # the names other tools read
    assert record["rows_per_generation"] == record["evaluations_per_generation"] * record["n_start_states"] * 100
    assert 0 < record["flop_floor_seconds_per_generation"] < record["model_seconds_per_generation"]
    assert 0 < record["model_rows_per_generation"] <= record["rows_per_generation"]  # twins share a model row
    assert record["flop_floor_seconds_model_rows"] <= record["flop_floor_seconds_per_generation"]


def test_bench_refuses_an_unknown_record_group(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["bench", "--only", "paper,speed"])
    assert exit_info.value.code == 2
    assert "unknown record group(s) speed; choose from model, generation, paper, ib" in capsys.readouterr().err


def test_baseline_trains_the_nn_policy_in_a_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "mountain-car", "--scale", "smoke", "--out", str(out), "--population-size", "12",
                 "--n-generations", "1", "--n-start-states", "20", "--n-eval-start-states", "30", "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["baseline", "nn-policy", str(out), "--generations", "3", "--population-size", "6",
                 "--no-progress"]) == 0
    summary = capsys.readouterr().out
    assert "complexity of the equivalent equation 1681 (paper: 1581)" in summary
    record = json.loads((out / "nn_policy.json").read_text())
    assert record["n_start_states"] == 20 and record["iterations"] == 3
    assert {row["start_states"] for row in record["real"]} == {"initial", "data"}
    from gprl.baselines.networks import NeuralPolicy

    policy = NeuralPolicy.from_dict(record["policy"])
    assert policy(np.array([-0.5, 0.0])).shape == (1,)
    assert len(pd.read_csv(out / "nn_policy_history.csv")) == 3
    assert main(["baseline", "sr", str(out), "--population-size", "20", "--generations", "2", "--samples", "500",
                 "--no-progress"]) == 0
    assert "symbolic-regression baseline" in capsys.readouterr().out
    regression = pd.read_csv(out / "sr_regression.csv")
    assert regression["error"].is_monotonic_decreasing and set(regression["action"]) == {"force"}
    front = gprl.load_front(out / "sr_front.json")
    assert front.complexities == tuple(regression["complexity"])  # one action: the combined front is its front
    assert set(pd.read_csv(out / "sr_front_real.csv")["start_states"]) == {"initial", "data"}
    assert main(["baseline", "nn-policy", str(tmp_path)]) == 2
    assert "is not a gprl run directory: it lacks config.json, data.parquet, model" in capsys.readouterr().err


def test_cart_pole_references_include_the_saturated_lqr_and_the_floor_of_failed_data_starts(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "cart-pole", "--scale", "smoke", "--out", str(out), "--no-progress"]) == 0
    summary = capsys.readouterr().out
    references = pd.read_csv(out / "reference_real.csv").set_index(["policy", "start_states"])["real_return"]
    floor = references[("floor (no policy does better)", "data")]
    for name in ("zero action", "saturated LQR"):
        assert references[(name, "data")] <= floor + 1e-9  # nothing beats the floor
    assert references[("saturated LQR", "initial")] > references[("zero action", "initial")]  # LQR balances longer
    assert "floor (no policy does better)" in summary and "NN policy 27.1" in summary
