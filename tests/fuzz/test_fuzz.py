"""Fuzzing the files gprl reads (``fuzz_cases.py``): every mutated front, data file and checkpoint
loads or fails with gprl's one-line error naming the file; no other exception, no hang,
bounded memory.

The default (CI) profile runs a fixed, derandomized set of a few thousand cases;
``GPRL_FUZZ_PROFILE=explore`` draws fresh ones, 50x as many (165,000). ``GPRL_FUZZ_REPORT=path.jsonl``
appends each category's counts (cases, gprl errors, loaded, other exceptions, hangs, peak memory).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
CASES = {"front": 2000, "data": 800, "checkpoint": 500}
EXPLORE = os.environ.get("GPRL_FUZZ_PROFILE") == "explore"


@pytest.mark.parametrize("category", list(CASES))
def test_mutated_files_load_or_fail_with_gprls_error(category: str) -> None:
    n_cases = CASES[category] * (50 if EXPLORE else 1)
    command = [sys.executable, str(HERE / "fuzz_cases.py"), category, str(n_cases), *(["--explore"] if EXPLORE else [])]
    result = subprocess.run(command, capture_output=True, text=True, timeout=36_000 if EXPLORE else 600)
    assert result.returncode == 0, result.stderr[-3000:]
    counts = json.loads(result.stdout.strip().splitlines()[-1])
    report = os.environ.get("GPRL_FUZZ_REPORT")
    if report:
        with open(report, "a", encoding="utf-8") as handle:
            handle.write(json.dumps(counts) + "\n")
    assert counts["cases"] >= n_cases
    assert counts["other_exceptions"] == 0, counts["examples"]
    assert counts["hangs"] == 0
    assert counts["unnamed_errors"] == 0, counts["unnamed_examples"]  # every message names the file
    assert counts["gprl_errors"] > 0 and counts["loaded"] > 0  # the mutations reach both outcomes
    assert counts["peak_rss_mb"] < 4096
