"""SIGKILL ``gprl run`` at random moments and resume each: every front must equal the uninterrupted one.

One uninterrupted run gives the reference front and its wall time. Then ``--kills`` runs are
started into fresh directories and killed with SIGKILL at a uniformly random moment of that
time -- while collecting, fitting, before the first checkpoint, between checkpoints or while
evaluating -- and rerun: with ``--resume`` where the run directory already holds a run, as a
user would. The resumed front.json must be byte-identical to the reference. One JSON line per
kill, then a summary::

    python examples/kill_and_resume.py --kills 20
    python examples/kill_and_resume.py --kills 3 --benchmark cart-pole
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GPRL = [str(Path(sys.executable).with_name("gprl"))]  # the console script of this environment


def run(arguments: list[str]) -> int:
    return subprocess.run([*GPRL, *arguments], capture_output=True, text=True).returncode


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=20)
    parser.add_argument("--benchmark", default="mountain-car")
    parser.add_argument("--generations", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0, help="seeds the kill moments")
    arguments = parser.parse_args(argv)
    base = ["run", arguments.benchmark, "--scale", "smoke", "--n-generations", str(arguments.generations),
            "--no-progress"]
    rng = random.Random(arguments.seed)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        started = time.perf_counter()
        assert run([*base, "--out", str(scratch / "reference")]) == 0, "the uninterrupted run failed"
        duration = time.perf_counter() - started
        reference = (scratch / "reference" / "front.json").read_bytes()
        results = []
        for kill in range(arguments.kills):
            out = scratch / f"kill-{kill}"
            moment = rng.uniform(0.05, 1.0) * duration
            process = subprocess.Popen([*GPRL, *base, "--out", str(out)], stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL)
            time.sleep(moment)
            killed = process.poll() is None
            process.kill()
            process.wait()
            had_checkpoint = (out / "checkpoint.json").is_file()
            had_config = (out / "config.json").is_file()
            code = run([*base, "--out", str(out), *(["--resume"] if had_config else [])])
            same = code == 0 and (out / "front.json").read_bytes() == reference
            record = {"kill": kill, "seconds": round(moment, 2), "killed_while_running": killed,
                      "checkpoint_existed": had_checkpoint, "config_existed": had_config, "exit_code": code,
                      "same_front": same}
            print(json.dumps(record), flush=True)
            results.append(record)
            shutil.rmtree(out, ignore_errors=True)
    summary = {"kills": len(results), "same_front": sum(r["same_front"] for r in results),
               "killed_before_first_checkpoint": sum(r["killed_while_running"] and not r["checkpoint_existed"]
                                                     for r in results),
               "killed_after_a_checkpoint": sum(r["killed_while_running"] and r["checkpoint_existed"] for r in results),
               "reference_seconds": round(duration, 1)}
    print(json.dumps(summary))
    return 0 if summary["same_front"] == summary["kills"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
