"""The ``gprl`` command line: ``collect``, ``fit``, ``run``, ``search``, ``evaluate``, ``bench``.

Every sub-command is a thin layer over the public Python API; it parses arguments, calls
the library, and prints a human-readable summary. Long work shows a progress bar.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

logger = logging.getLogger("gprl")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gprl`` console script; returns the process exit code."""
    parser = build_parser()
    arguments = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if arguments.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(arguments.handler(arguments) or 0)
    except (ValueError, TypeError, LookupError, FileNotFoundError, ImportError) as error:
        print(f"gprl {arguments.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gprl {arguments.command}: interrupted", file=sys.stderr)
        return 130


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gprl",
        description="Interpretable policy equations by genetic programming on world models.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    from gprl.cli import commands as handlers  # local: keeps `gprl --help` fast

    collect = commands.add_parser("collect", help="generate batch transition data for a benchmark")
    collect.add_argument("benchmark", help="mountain-car, cart-pole, industrial-benchmark or a gymnasium id")
    collect.add_argument("-n", "--n-transitions", type=int, default=None, help="default: the paper's size")
    collect.add_argument("--episode-length", type=int, default=None)
    collect.add_argument("--seed", type=int, default=0)
    collect.add_argument("-o", "--out", type=Path, default=None, help="CSV or Parquet file (default: <benchmark>.parquet)")
    collect.set_defaults(handler=handlers.collect)

    fit = commands.add_parser("fit", help="train a world model on a data file and report its errors")
    fit.add_argument("data", type=Path, help="transitions file (.csv or .parquet)")
    fit.add_argument("--world-model", default=None, help="registered world model (default: mlp; recurrent for history data)")
    fit.add_argument("--seed", type=int, default=0)
    fit.add_argument("--max-epochs", type=int, default=None)
    fit.add_argument("-o", "--out", type=Path, default=None, help="model directory (default: <data>-model)")
    fit.add_argument("--rollout-steps", type=int, default=50, help="open-loop rollout length for the error report")
    fit.set_defaults(handler=handlers.fit)

    run = commands.add_parser("run", help="collect, fit, search and evaluate: the whole GPRL pipeline")
    run.add_argument("benchmark", help="mountain-car, cart-pole or industrial-benchmark")
    run.add_argument("--scale", choices=("quick", "paper"), default="quick")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--data", type=Path, default=None, help="use this transitions file instead of collecting")
    run.add_argument("--model", type=Path, default=None, help="use this model directory instead of fitting")
    run.add_argument("--out", type=Path, default=None, help="run directory (default: runs/<benchmark>-<scale>-seed<seed>)")
    run.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    run.add_argument("--population-size", type=int, default=None)
    run.add_argument("--n-generations", type=int, default=None)
    run.add_argument("--n-start-states", type=int, default=None)
    run.add_argument("--start-states", choices=("initial", "data"), default=None)
    run.add_argument("--max-seconds", type=float, default=None, help="stop the search after this wall time")
    run.add_argument("--no-progress", action="store_true")
    run.set_defaults(handler=handlers.run)

    evaluate = commands.add_parser("evaluate", help="score a front.json on the real dynamics")
    evaluate.add_argument("front", type=Path)
    evaluate.add_argument("--n-start-states", type=int, default=1000)
    evaluate.add_argument("--start-states", choices=("initial", "data"), default="initial")
    evaluate.add_argument("--data", type=Path, default=None, help="transitions for the 'data' protocol")
    evaluate.add_argument("--seed", type=int, default=1)
    evaluate.add_argument("-o", "--out", type=Path, default=None, help="write the scores as CSV")
    evaluate.set_defaults(handler=handlers.evaluate)

    bench = commands.add_parser("bench", help="measure fitness and model speed (JSON lines)")
    bench.add_argument("--quick", action="store_true", help="small sizes, for a smoke test")
    bench.add_argument("--generations", type=int, default=3)
    bench.add_argument("--seed", type=int, default=0)
    bench.set_defaults(handler=handlers.bench)
    return parser


def print_json_line(record: dict) -> None:
    """Write one JSON-lines record to stdout (flushed, so long benchmarks stream)."""
    print(json.dumps(record), flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
