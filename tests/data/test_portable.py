"""Portable-numerics collection: the same data on every CPU, numpy's dispatch really off."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys

import numpy as np
import pytest

from gprl.data import Transitions
from gprl.data.portable import PORTABLE_NUMERICS, collect_portably


# sha256 of the float64 values of collect_portably(benchmark, n, seed=3), recorded on an AMD EPYC
# with AVX-512, where the in-process IB data differ from these. The paper's shared IB data were
# collected the same way on an EPYC without AVX-512; their digest (3076b70f..., in
# results/paper/industrial-benchmark/run-seed0/inputs.json) was met on both machines.
PORTABLE_DIGESTS = {
    ("industrial-benchmark", 1500): "343aaf8f55ce275f",
    ("cart-pole", 300): "6be02025ee3b7358",
}


@pytest.mark.parametrize("benchmark, n", sorted(PORTABLE_DIGESTS))
def test_portable_collection_gives_the_same_data_on_every_cpu(tmp_path, benchmark, n):
    path = collect_portably(benchmark, n, seed=3, path=tmp_path / "data.parquet", progress=False)

    values = np.ascontiguousarray(Transitions.load(path).frame.to_numpy(dtype=np.float64))
    assert hashlib.sha256(values.tobytes()).hexdigest()[:16] == PORTABLE_DIGESTS[benchmark, n]
    assert len(values) == n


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
