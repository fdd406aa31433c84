"""Collect data with the same floating-point results on any x86 machine.

numpy picks its ufunc kernels by the CPU it runs on: with AVX-512 (``X86_V4``) ``exp``,
``sin``, ``power`` and friends go through SIMD code whose last bits differ from the baseline
kernels, and OpenBLAS picks its ``dot`` kernel the same way. The Industrial Benchmark is
chaotic, so the official package's noise and dynamics amplify those bits: 100,000 transitions
collected with seed 0 on an AVX-512 machine and on an AVX2 one were different data sets, and a
world model committed from one could not be matched by the data collected again on the other.

:func:`collect_portably` collects in a child process that numpy and OpenBLAS start with their
baseline kernels only (``NPY_DISABLE_CPU_FEATURES``, ``OPENBLAS_CORETYPE``; both are read at
import, so the parent's numpy cannot be switched). On an AVX2 machine the baseline kernels
gave bit-identical Industrial Benchmark data to the dispatched ones, so portable data equal
what ``collect_transitions`` gives there. The rest of gprl keeps the fast kernels.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

#: Environment of the collecting process: numpy's x86 dispatch targets above the baseline
#: (names of numpy 2.x; unknown names are ignored) and OpenBLAS's oldest 64-bit x86 core.
PORTABLE_NUMERICS: Mapping[str, str] = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "Nehalem",
}


def collect_portably(benchmark: str, n_transitions: int | None, *, seed: int, path: str | os.PathLike[str],
                     progress: bool | None = None) -> Path:
    """Collect ``benchmark`` data (as :func:`gprl.data.collect_transitions`) and save it to
    ``path`` (atomically), computed with :data:`PORTABLE_NUMERICS`.

    Raises:
        RuntimeError: the collecting process failed; its error output has been shown.
    """
    command = [sys.executable, "-m", "gprl.data.portable", benchmark, str(Path(path)), "--seed", str(seed)]
    if n_transitions is not None:
        command += ["--n-transitions", str(n_transitions)]
    if progress is not None:
        command.append("--progress" if progress else "--no-progress")
    completed = subprocess.run(command, env={**os.environ, **PORTABLE_NUMERICS}, check=False)
    if completed.returncode != 0:
        raise RuntimeError(
            f"collecting {benchmark} data (seed {seed}) in a portable-numerics process failed with "
            f"exit status {completed.returncode}; its error is printed above."
        )
    return Path(path)


def _main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m gprl.data.portable", description=collect_portably.__doc__)
    parser.add_argument("benchmark")
    parser.add_argument("path")
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--n-transitions", type=int, default=None)
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None)
    arguments = parser.parse_args(argv)
    from gprl.data.collect import collect_transitions

    data = collect_transitions(arguments.benchmark, arguments.n_transitions, seed=arguments.seed,
                               progress=arguments.progress)
    data.save(arguments.path)


if __name__ == "__main__":
    _main()
