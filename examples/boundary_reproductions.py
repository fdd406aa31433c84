"""Issue 11's probe findings, rerun: each bad input through the ``gprl`` command line, and what it says now.

Every case rebuilds one input the probe found to hang, exhaust memory, print a traceback or
give a silently wrong result (a huge ``history`` in a 622-byte front, 200,000 variable names,
a sidecar asking for 10^7 substeps, a reversed variable order, a NaN model, two runs in one
directory, ...), runs the command a user would run on it in this process, and records the
exit status, the seconds it took and the one line on stderr. The table goes to stdout and,
with ``--out``, to a Markdown file::

    python examples/boundary_reproductions.py --out results/issue-11/reproductions.md
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch

import gprl
from gprl.cli.main import main
from gprl.data.io import sidecar_path
from gprl.search.checkpoint import checksum

ROOT = Path(__file__).resolve().parents[1]
FRONT = ROOT / "results/cart-pole/run-seed0/front.json"


@dataclasses.dataclass
class Outcome:
    case: str
    command: str
    exit_code: int
    seconds: float
    message: str


def run_cli(arguments: list[str]) -> tuple[int, float, str]:
    """``gprl ARGUMENTS`` in this process: exit status, seconds and stderr (its last line)."""
    err = io.StringIO()
    started = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(arguments)
        except SystemExit as exit_:  # argparse's own errors
            code = int(exit_.code or 0)
    lines = [line for line in err.getvalue().splitlines() if line.strip()]
    return code, time.perf_counter() - started, lines[-1] if lines else ""


def edited_front(directory: Path, name: str, change: Callable[[dict], None]) -> Path:
    document = json.loads(FRONT.read_text())
    change(document)
    path = directory / name
    path.write_text(json.dumps(document))
    return path


def front_cases(directory: Path) -> list[tuple[str, list[str]]]:
    """The front files of the probe: sizes a small file asks for, numbers and nesting out of range."""
    cases = {
        "front: history 10^6 in a small file": lambda d: d.update(history=10**6),
        "front: 200,000 variable names": lambda d: d.update(variables=[f"v{i}" for i in range(200_000)]),
        "front: complexity 10^400": lambda d: d["entries"][0].update(complexity=10**400),
        "front: expression nested 5,000 deep": lambda d: d["entries"][0].update(
            expressions=["(" * 5000 + "theta" + ")" * 5000]),
        "front: variables in reversed order": lambda d: d.update(variables=d["variables"][::-1], normalization=None),
        "front: a Python expression": lambda d: d["entries"][0].update(expressions=["__import__('os').getcwd()"]),
    }
    rows = []
    for index, (case, change) in enumerate(cases.items()):
        path = edited_front(directory, f"front{index}.json", change)
        rows.append((case, ["evaluate", str(path), "--n-start-states", "2", "--no-progress"]))
    (directory / "a-directory.json").mkdir()
    rows.append(("front: a directory named as the front", ["evaluate", str(directory / "a-directory.json"),
                                                          "--no-progress"]))
    rows.append(("evaluate F -o F (would overwrite its input)",
                 ["evaluate", str(FRONT), "-o", str(FRONT), "--n-start-states", "2", "--no-progress"]))
    return rows


def data_cases(directory: Path) -> list[tuple[str, list[str]]]:
    """Data files and sidecars: huge substeps and horizon, numbers that overflow the model."""
    data = gprl.collect_transitions("gprl/MountainCar-v0", 600, seed=0, progress=False)
    data.save(directory / "mc.parquet")
    rows = []
    for key, value in (("n_substeps", 10**7), ("horizon", 10**9)):
        path = directory / f"{key}.csv"
        data.save(path)
        sidecar = sidecar_path(path)
        document = json.loads(sidecar.read_text())
        document["env_kwargs"][key] = value
        sidecar.write_text(json.dumps(document))
        rows.append((f"data sidecar: {key} {value:.0e}", ["fit", str(path), "--max-epochs", "1", "--out",
                                                          str(directory / f"model-{key}"), "--no-progress"]))
    frame = data.frame.copy()
    for column in [c for c in frame.columns if c.startswith(("state_", "next_state_"))]:
        frame[column] = frame[column] * 1e300
    dataclasses.replace(data, frame=frame).save(directory / "huge.parquet")
    rows.append(("fit on data scaled by 1e300", ["fit", str(directory / "huge.parquet"), "--max-epochs", "2",
                                                 "--out", str(directory / "model-huge"), "--no-progress"]))
    return rows


def model_cases(directory: Path) -> list[tuple[str, list[str]]]:
    """World models that do not fit the data, or give NaN."""
    data = gprl.collect_transitions("gprl/MountainCar-v0", 600, seed=0, progress=False)
    model = gprl.MLPWorldModel(seed=0, max_epochs=1, progress=False).fit(data)
    model.save(directory / "mc-model")
    rows = [("a mountain-car model for a cart-pole run",
             ["run", "cart-pole", "--scale", "smoke", "--model", str(directory / "mc-model"),
              "--out", str(directory / "run-wrong-model"), "--no-progress"])]
    with torch.no_grad():
        for weight in model.dynamics_.weights:
            weight.fill_(float("nan"))
    model._build_kernels()
    model.save(directory / "nan-model")
    data.save(directory / "mc-data.parquet")
    rows.append(("a world model with NaN weights", ["run", "mountain-car", "--scale", "smoke", "--data",
                                                    str(directory / "mc-data.parquet"), "--model",
                                                    str(directory / "nan-model"), "--out",
                                                    str(directory / "run-nan"), "--no-progress"]))
    metadata = json.loads((directory / "mc-model/model.json").read_text())
    (directory / "future-model").mkdir()
    for item in (directory / "mc-model").iterdir():
        (directory / "future-model" / item.name).write_bytes(item.read_bytes())
    (directory / "future-model/model.json").write_text(json.dumps({**metadata, "format_version": 7}))
    rows.append(("model.json from a newer gprl", ["run", "mountain-car", "--scale", "smoke", "--data",
                                                  str(directory / "mc-data.parquet"), "--model",
                                                  str(directory / "future-model"), "--out",
                                                  str(directory / "run-future"), "--no-progress"]))
    return rows


def run_directory_cases(directory: Path) -> list[tuple[str, list[str]]]:
    """Run directories: a second writer, a resume with other settings, an edited checkpoint."""
    run = directory / "run"
    code, _, message = run_cli(["run", "mountain-car", "--scale", "smoke", "--out", str(run), "--no-progress"])
    if code != 0:
        raise RuntimeError(f"the smoke run the run-directory cases need failed: {message}")
    smoke = ["--scale", "smoke", "--no-progress"]

    def copy(name: str, change: Callable[[dict], None] | None = None, reseal: bool = False) -> Path:
        target = directory / name
        shutil.copytree(run, target)
        if change is not None:
            state = json.loads((target / "checkpoint.json").read_text())
            change(state)
            if reseal:
                state["checksum"] = checksum(state)
            (target / "checkpoint.json").write_text(json.dumps(state))
        return target

    def poison(state: dict) -> None:
        state["fitness_cache"]["entries"][0][1] = 5.0  # mountain car's returns are at most 0

    return [
        ("resume with another seed", ["run", "mountain-car", *smoke, "--out", str(copy("seed")), "--resume",
                                      "--seed", "7"]),
        ("a second run into a finished run's --out", ["run", "mountain-car", *smoke, "--out", str(copy("again"))]),
        ("a checkpoint whose fitness cache was edited",
         ["run", "mountain-car", *smoke, "--out", str(copy("edited", poison)), "--resume"]),
        ("the same edit, checksum resealed", ["run", "mountain-car", *smoke, "--out",
                                              str(copy("sealed", poison, reseal=True)), "--resume"]),
    ]


def file_mode_case(directory: Path) -> Outcome:
    """Files gprl writes follow the umask (they were 0600 whatever it was)."""
    previous = os.umask(0o022)
    try:
        path = gprl.collect_transitions("gprl/MountainCar-v0", 200, seed=0, progress=False).save(directory / "m.parquet")
    finally:
        os.umask(previous)
    mode = oct(path.stat().st_mode & 0o777)
    return Outcome("file mode under umask 022", "Transitions.save(...)", 0, 0.0, f"mode {mode} (0o644 expected)")


def _cell(text: str) -> str:
    """Text safe inside a Markdown table cell."""
    return text.replace("|", "\\|")


def main_script(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="also write the table as Markdown here")
    options = parser.parse_args(argv)
    outcomes: list[Outcome] = []
    with tempfile.TemporaryDirectory() as temporary:
        directory = Path(temporary)
        for builder in (front_cases, data_cases, model_cases, run_directory_cases):
            for case, arguments in builder(directory):
                code, seconds, message = run_cli(arguments)
                shown = " ".join(Path(a).name if a.startswith(temporary) else a for a in arguments)
                outcomes.append(Outcome(case, f"gprl {shown}", code, seconds, message.replace(temporary, "…")))
                print(f"{case}: exit {code} in {seconds:.2f} s: {outcomes[-1].message}", flush=True)
        outcomes.append(file_mode_case(directory))
    table = ["| case | command | exit | seconds | what gprl says now |", "|---|---|---|---|---|"]
    table += [f"| {o.case} | `{o.command}` | {o.exit_code} | {o.seconds:.2f} | {_cell(o.message)} |" for o in outcomes]
    if options.out is not None:
        options.out.parent.mkdir(parents=True, exist_ok=True)
        options.out.write_text("# Issue 11's probe findings, rerun\n\n" + "\n".join(table) + "\n")
    print("\n".join(table))
    return 0


if __name__ == "__main__":
    sys.exit(main_script())
