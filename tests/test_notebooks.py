"""The tutorials in notebooks/: committed without outputs, and they run headless at a small scale.

Each notebook's code cells run in order as one script in a fresh interpreter (matplotlib's
Agg backend, ``GPRL_NOTEBOOK_SCALE=small``), so a tutorial that no longer matches the API
fails here, without Jupyter being installed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def code_of(path: Path) -> str:
    notebook = json.loads(path.read_text(encoding="utf-8"))
    return "\n\n".join("".join(cell["source"]) for cell in notebook["cells"] if cell["cell_type"] == "code")


def test_the_three_tutorials_exist_and_are_committed_without_outputs():
    assert [path.name for path in NOTEBOOKS] == ["01_quickstart.ipynb", "02_world_models.ipynb",
                                                 "03_industrial_benchmark.ipynb"]
    for path in NOTEBOOKS:
        notebook = json.loads(path.read_text(encoding="utf-8"))
        code_cells = [cell for cell in notebook["cells"] if cell["cell_type"] == "code"]
        assert notebook["nbformat"] == 4 and code_cells
        assert all(cell["outputs"] == [] and cell["execution_count"] is None for cell in code_cells), path.name


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[path.stem for path in NOTEBOOKS])
def test_the_tutorial_runs_headless(path, tmp_path):
    environment = {**os.environ, "MPLBACKEND": "Agg", "GPRL_NOTEBOOK_SCALE": "small"}
    result = subprocess.run([sys.executable, "-c", code_of(path)], cwd=tmp_path, env=environment,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
