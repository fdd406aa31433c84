"""Several runs of one experiment on one data set and one world model.

The paper runs its ten searches per benchmark, and its baselines, on one world model, so
that what differs between runs is the search and not the model. :func:`run_sharing` runs
(or resumes) one ``gprl run`` directory; the first run collects the data and fits the model
and they are then copied, atomically, to a ``shared`` directory that every later run uses.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd

from gprl.cli.run import run_pipeline
from gprl.settings import ExperimentSettings


def run_sharing(settings: ExperimentSettings, directory: Path, shared: Path) -> bool:
    """Run or resume the run in ``directory`` on the data and model in ``shared``.

    Returns:
        False when the run had finished already (its files are only read back), else True.
    """
    if (directory / "front_real.csv").is_file() and (directory / "history.csv").is_file():
        return False
    first = not (shared / "model").is_dir()
    run_pipeline(
        settings, directory,
        data_path=None if first else shared / "data.parquet",
        model_path=None if first else shared / "model",
        resume=(directory / "config.json").is_file(),
        progress=False,
    )
    if first:  # the first run's data and model serve every other run
        share(directory, shared)
    return True


def share(directory: Path, shared: Path) -> None:
    """Copy a run's data and model to ``shared`` (atomically: a half copy is never used)."""
    staging = shared.with_name(shared.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    shutil.copy2(directory / "data.parquet", staging / "data.parquet")
    shutil.copytree(directory / "model", staging / "model")
    staging.rename(shared)


def front_table(directory: Path) -> pd.DataFrame:
    """One run's front: complexity, model return and a ``real_return_<protocol>`` per start protocol."""
    real = pd.read_csv(directory / "front_real.csv")
    table = real.pivot_table(index=["complexity", "model_return"], columns="start_states", values="real_return")
    table.columns = [f"real_return_{protocol}" for protocol in table.columns]
    return table.reset_index()


def median_fronts(fronts: pd.DataFrame, *, by: list[str]) -> pd.DataFrame:
    """Per group (``by``) and complexity level: medians over seeds of each run's best entry so far.

    ``fronts`` holds :func:`front_table` rows with the ``by`` columns and ``seed``. A run with
    no entry at a level contributes its best simpler one, as the paper's median fronts do.
    """
    rows = []
    for keys, group in fronts.groupby(by):
        keys = keys if isinstance(keys, tuple) else (keys,)
        real_columns = [column for column in group.columns if column.startswith("real_return_")
                        and group[column].notna().any()]
        for level in sorted(group["complexity"].unique()):
            best = []
            for _, run in group.groupby("seed"):
                simpler = run[run["complexity"] <= level]
                if len(simpler):
                    best.append(simpler.loc[simpler["model_return"].idxmax()])
            picked = pd.DataFrame(best)
            rows.append({**dict(zip(by, keys)), "complexity": level, "n_seeds": len(picked),
                         "median_model_return": float(picked["model_return"].median()),
                         **{f"median_{column}": float(picked[column].median()) for column in real_columns}})
    return pd.DataFrame(rows)
