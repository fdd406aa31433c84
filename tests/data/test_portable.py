"""Portable-numerics collection: same data as in-process here, numpy's dispatch really off."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

from gprl.data import Transitions, collect_transitions
from gprl.data.portable import PORTABLE_NUMERICS, collect_portably


@pytest.mark.parametrize("benchmark, n", [("industrial-benchmark", 1500), ("cart-pole", 300)])
def test_portable_collection_equals_in_process_collection_here(tmp_path, benchmark, n):
    path = collect_portably(benchmark, n, seed=3, path=tmp_path / "data.parquet", progress=False)

    portable = Transitions.load(path)
    in_process = collect_transitions(benchmark, n, seed=3, progress=False)
    assert portable == in_process


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="numpy's x86 dispatch targets")
def test_portable_numerics_switch_off_every_dispatch_target_of_this_numpy():
    probe = ("import json; from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__ as f; "
             "print(json.dumps({'targets': list(__cpu_dispatch__), 'on': [k for k, v in f.items() if v]}))")
    report = json.loads(subprocess.run([sys.executable, "-c", probe], env={**os.environ, **PORTABLE_NUMERICS},
                                       check=True, capture_output=True, text=True).stdout)

    disabled = set(PORTABLE_NUMERICS["NPY_DISABLE_CPU_FEATURES"].split())
    assert set(report["targets"]) <= disabled, "a numpy upgrade added a dispatch target PORTABLE_NUMERICS misses"
    assert not set(report["on"]) & set(report["targets"])


def test_failed_portable_collection_names_the_benchmark(tmp_path, capfd):
    with pytest.raises(RuntimeError, match="no-such-benchmark"):
        collect_portably("no-such-benchmark", 10, seed=0, path=tmp_path / "data.parquet", progress=False)
    assert not (tmp_path / "data.parquet").exists()
    assert "no-such-benchmark" in capfd.readouterr().err
