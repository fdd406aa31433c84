"""A run directory is guarded: one writer, a resume that continues the same run, a checkpoint
that cannot be swapped, edited or poisoned, and a resume that works even before the first checkpoint."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from gprl.cli.main import main
from gprl.cli.run_directory import run_finished
from gprl.search.checkpoint import checksum, restore_generator

RUN = ["run", "mountain-car", "--scale", "smoke", "--no-progress"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "run"
    assert main([*RUN, "--out", str(out)]) == 0
    return out


def copy_of(finished: Path, tmp_path: Path) -> Path:
    target = tmp_path / "run"
    shutil.copytree(finished, target)
    return target


def error_of(capsys) -> str:
    return capsys.readouterr().err.strip()


def test_a_second_run_cannot_write_a_directory_that_a_live_run_holds(tmp_path, capsys) -> None:
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        out = tmp_path / "run"
        out.mkdir()
        (out / ".gprl-run.lock").write_text(json.dumps({"pid": sleeper.pid, "host": socket.gethostname(),
                                                        "started": "now"}))
        assert main([*RUN, "--out", str(out)]) == 2
        assert f"is being written by another gprl run (pid {sleeper.pid}" in error_of(capsys)
    finally:
        sleeper.kill()
        sleeper.wait()
    assert main([*RUN, "--out", str(out)]) == 0  # the dead run's lock is taken over
    assert not (out / ".gprl-run.lock").exists()  # and released at the end


def test_resume_refuses_other_settings_and_other_inputs(finished, tmp_path, capsys) -> None:
    run = copy_of(finished, tmp_path)
    assert main([*RUN, "--out", str(run), "--resume", "--seed", "3"]) == 2
    assert "holds a run with seed=0, but 3 was asked for" in error_of(capsys)
    other = tmp_path / "other.parquet"
    assert main(["collect", "mountain-car", "--n-transitions", "300", "--seed", "5", "--out", str(other),
                 "--no-progress"]) == 0
    capsys.readouterr()
    assert main([*RUN, "--out", str(run), "--resume", "--data", str(other)]) == 2
    assert "is not the data this run was started on" in error_of(capsys)
    assert main([*RUN, "--out", str(run), "--resume", "--n-generations", "3"]) == 0  # how long may change


def test_resume_may_score_the_front_on_other_real_starts_and_keeps_that_choice(finished, tmp_path) -> None:
    run = copy_of(finished, tmp_path)
    zero = (run / "zero_action_real.csv").read_text()
    assert main([*RUN, "--out", str(run), "--resume", "--eval-seed", "7"]) == 0
    assert json.loads((run / "config.json").read_text())["eval_seed"] == 7
    assert (run / "zero_action_real.csv").read_text() != zero  # other starts, other returns
    moved = (run / "zero_action_real.csv").read_text()
    assert main([*RUN, "--out", str(run), "--resume"]) == 0  # no --eval-seed: the stored one
    assert (run / "zero_action_real.csv").read_text() == moved
    assert (run / "front.json").read_text() == (finished / "front.json").read_text()


def test_a_run_is_finished_once_it_wrote_its_results_or_when_it_cannot_resume(finished, tmp_path) -> None:
    run = copy_of(finished, tmp_path)
    assert run_finished(run)
    (run / "reference_real.csv").unlink()  # killed while it evaluated the references
    assert not run_finished(run)
    (run / "checkpoint.json").unlink()  # committed results of a gprl before reference tables
    assert run_finished(run)
    (run / "front_real.csv").unlink()
    assert not run_finished(run)


def _edit_checkpoint(run: Path, change, *, reseal: bool) -> None:
    path = run / "checkpoint.json"
    state = json.loads(path.read_text())
    change(state)
    if reseal:
        state["checksum"] = checksum(state)
    path.write_text(json.dumps(state))


@pytest.mark.parametrize("change, reseal, message", [
    # a checkpoint written before the cache had a file of its own holds it inline
    (lambda s: s["fitness_cache"]["entries"].append(["x", 5.0]), False, "was modified or damaged"),
    (lambda s: s["fitness_cache"]["entries"].append(["x", 5.0]), True, "caches a fitness of 5.0, impossible"),
    (lambda s: s["search_parameters"].__setitem__("population_size", 999), True,
     "is of a search with population_size=999, not 20"),
    (lambda s: s.__setitem__("format", "gprl-checkpoint/2"), True,
     "was written by a newer gprl (format 'gprl-checkpoint/2'; this gprl reads 'gprl-checkpoint/1')"),
])
def test_an_edited_or_foreign_checkpoint_is_refused(finished, tmp_path, capsys, change, reseal, message) -> None:
    run = copy_of(finished, tmp_path)
    _edit_checkpoint(run, change, reseal=reseal)
    assert main([*RUN, "--out", str(run), "--resume", "--n-generations", "3"]) == 2
    assert message in error_of(capsys)


def test_a_poisoned_cache_file_is_left_out_and_the_run_resumes(finished, tmp_path, capsys) -> None:
    run = copy_of(finished, tmp_path)
    path = run / "checkpoint.cache.json"
    state = json.loads(path.read_text())
    state["entries"].append(["x", 5.0])
    state["checksum"] = checksum(state)
    path.write_text(json.dumps(state))
    assert main([*RUN, "--out", str(run), "--resume", "--n-generations", "3"]) == 0, error_of(capsys)
    assert "was not used: it caches a fitness of 5.0, impossible on this task" in error_of(capsys)


def test_a_run_killed_before_its_first_checkpoint_resumes_without_collecting_again(finished, tmp_path) -> None:
    run = copy_of(finished, tmp_path)
    for name in ("checkpoint.json", "front.json", "front_real.csv", "history.csv"):
        (run / name).unlink()
    stamp = os.stat(run / "data.parquet").st_mtime_ns
    assert main([*RUN, "--out", str(run), "--resume"]) == 0
    assert os.stat(run / "data.parquet").st_mtime_ns == stamp
    assert (run / "front.json").read_text() == (finished / "front.json").read_text()


def test_a_checkpoint_cannot_name_an_arbitrary_numpy_attribute() -> None:
    with pytest.raises(ValueError, match="names bit generator 'load'; expected one of PCG64"):
        restore_generator({"bit_generator": "load", "state": {}})


def test_resume_accepts_the_data_file_the_run_was_started_on(tmp_path, capsys) -> None:
    data = tmp_path / "mc.parquet"
    assert main(["collect", "mountain-car", "--n-transitions", "600", "--seed", "2", "--out", str(data),
                 "--no-progress"]) == 0
    run = tmp_path / "run"
    assert main([*RUN, "--out", str(run), "--data", str(data), "--n-generations", "1"]) == 0
    capsys.readouterr()
    for given in (data, run / "data.parquet"):  # the file given, or the run's own copy of it
        assert main([*RUN, "--out", str(run), "--resume", "--data", str(given), "--n-generations", "2"]) == 0, \
            error_of(capsys)


def test_resume_accepts_the_same_data_written_with_other_bytes_but_not_other_values(tmp_path, capsys) -> None:
    """Parquet bytes also record the writer (pyarrow 27 wrote other bytes than 26.0.1 for the
    same table): a resume compares the data's values too."""
    import pyarrow.parquet as pq

    data = tmp_path / "mc.parquet"
    assert main(["collect", "mountain-car", "--n-transitions", "600", "--seed", "2", "--out", str(data),
                 "--no-progress"]) == 0
    run = tmp_path / "run"
    assert main([*RUN, "--out", str(run), "--data", str(data), "--n-generations", "1"]) == 0
    table = pq.read_table(data)
    rewritten = tmp_path / "rewritten.parquet"
    pq.write_table(table, rewritten, compression="zstd", row_group_size=100)  # same values, other bytes
    assert rewritten.read_bytes() != data.read_bytes()
    capsys.readouterr()
    assert main([*RUN, "--out", str(run), "--resume", "--data", str(rewritten), "--n-generations", "2"]) == 0, \
        error_of(capsys)

    changed = tmp_path / "changed.parquet"
    index = next(i for i, field in enumerate(table.schema) if str(field.type) == "double")  # a state, say
    values = table.column(index).to_numpy().copy()
    values[7] += 1e-9
    pq.write_table(table.set_column(index, table.column_names[index], [values]), changed)
    assert main([*RUN, "--out", str(run), "--resume", "--data", str(changed), "--n-generations", "3"]) == 2
    assert "is not the data this run was started on" in error_of(capsys)


def test_a_run_recorded_before_values_digests_gains_one_on_resume(finished, tmp_path) -> None:
    run = copy_of(finished, tmp_path)
    inputs = run / "inputs.json"
    recorded = json.loads(inputs.read_text())
    old = {key: value for key, value in recorded.items() if not key.endswith("_values")}
    inputs.write_text(json.dumps(old))
    assert main([*RUN, "--out", str(run), "--resume", "--n-generations", "3"]) == 0
    assert json.loads(inputs.read_text())["data_values"] == recorded["data_values"]
