"""Reproduce the paper's experiments, baselines, tables and figures: ``gprl reproduce`` as a script.

The same code as the command line (:mod:`gprl.cli.reproduce`): per benchmark one data set and
world model, ``--runs`` GPRL searches on it, the NN-policy and symbolic-regression baselines
on the same model, then ``OUT/REPORT.md`` with the figures and our numbers beside the paper's.
Rerun the same command to resume a killed reproduction. Usage::

    python examples/reproduce_paper.py --scale paper --runs 3 --workers 2 --out results
    python examples/reproduce_paper.py --quick --out /tmp/reproduce    # seconds: smoke scale, mountain car
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

from gprl.cli.reproduce import DEFAULT_BENCHMARKS, reproduce


def main(argv: Sequence[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("benchmarks", nargs="*", default=list(DEFAULT_BENCHMARKS))
    parser.add_argument("--scale", choices=("smoke", "quick", "paper"), default="paper")
    parser.add_argument("--runs", type=int, default=10, help="GPRL runs per benchmark (the paper: 10)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--quick", action="store_true", help="smoke scale, mountain car, 2 runs: for CI")
    arguments = parser.parse_args(argv)
    if arguments.quick:
        arguments.benchmarks, arguments.scale, arguments.runs = ["mountain-car"], "smoke", 2
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    report = reproduce(arguments.benchmarks, scale=arguments.scale, n_runs=arguments.runs,
                       workers=arguments.workers, out=arguments.out, progress=False)
    print(f"report: {report}")
    return report


if __name__ == "__main__":
    main()
