"""Mutation fuzzing of the files gprl reads: fronts, data (CSV + sidecar) and checkpoints.

Run as a script in a child process, so that the memory bound (``RLIMIT_AS``) and the
per-case time limit (``SIGALRM``) apply to the fuzzing alone::

    python tests/fuzz/fuzz_cases.py CATEGORY N_CASES [--explore]

Cases come from hypothesis (derandomized: the same cases on every run unless ``--explore``).
Each case mutates a valid file -- values replaced by random JSON (huge integers, NaN-like
strings, nesting), keys dropped or added, expression text spliced with grammar tokens, files
truncated -- and loads it the way the command line does. It must load, or fail with an
error the command line reports as one line (``gprl.cli.errors.INPUT_ERRORS``). Anything else,
a case running past the limit, or the memory bound, is counted. The last line printed is
JSON: cases, gprl_errors, loaded, other_exceptions (with examples), hangs, peak_rss_mb.
"""

from __future__ import annotations

import json
import resource
import signal
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
MEMORY_BOUND = 6 * 1024**3  # address space of this process
CASE_SECONDS = 10

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(min_value=-(10**30), max_value=10**400)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=30),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=20,
)
TOKENS = st.sampled_from(["(", ")", "+", "-", "*", "/", "if(", ",", "tanh(", "abs(", " and ", " < ", "1e308",
                          "1e-320", "theta", "rho", "x", "__import__", "'", "0x1", "nan", "inf", "9" * 400])


class Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise Timeout()


def mutate_json(document, data) -> object:
    """One structural mutation of a JSON document, drawn by hypothesis."""
    paths = []

    def walk(node, path):
        paths.append(path)
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, (*path, key))
        elif isinstance(node, list):
            for index, value in enumerate(node[:5]):
                walk(value, (*path, index))

    walk(document, ())
    path = data.draw(st.sampled_from(paths[1:] or paths))
    action = data.draw(st.sampled_from(["replace", "delete", "splice", "grow"]))
    parent = document
    for key in path[:-1]:
        parent = parent[key]
    if not path:
        return data.draw(JSON_VALUES)
    key = path[-1]
    if action == "delete" and isinstance(parent, dict):
        del parent[key]
    elif action == "splice" and isinstance(parent[key], str):
        text = parent[key]
        at = data.draw(st.integers(0, len(text)))
        parent[key] = text[:at] + "".join(data.draw(st.lists(TOKENS, min_size=1, max_size=8))) + text[at:]
    elif action == "grow" and isinstance(parent[key], list) and parent[key]:
        parent[key] = parent[key] * data.draw(st.integers(2, 50))
    else:
        parent[key] = data.draw(JSON_VALUES)
    return document


def front_case(data, scratch: Path) -> None:
    from gprl import load_front

    source = ROOT / data.draw(st.sampled_from(["results/cart-pole/run-seed0/front.json",
                                                "results/industrial-benchmark/run-seed0/front.json"]))
    text = json.dumps(mutate_json(json.loads(source.read_text()), data))
    if data.draw(st.booleans()) and data.draw(st.booleans()):
        text = text[: data.draw(st.integers(0, len(text)))]
    path = scratch / "front.json"
    path.write_text(text)
    front = load_front(path)
    for entry in front.entries[:3]:
        str(entry.policy)


def data_case(data, scratch: Path) -> None:
    from gprl import Transitions
    from gprl.envs import make_physics

    path = scratch / "data.csv"
    sidecar = scratch / "data.meta.json"
    ORIGINAL.save(path)
    if data.draw(st.booleans()):
        sidecar.write_text(json.dumps(mutate_json(json.loads(sidecar.read_text()), data)))
    else:
        lines = path.read_text().splitlines()
        row = data.draw(st.integers(0, len(lines) - 1))
        cells = lines[row].split(",")
        cell = data.draw(st.integers(0, len(cells) - 1))
        cells[cell] = data.draw(st.sampled_from(["", "nan", "inf", "1e400", "x", "-0", "1,2", '"', str(10**30)]))
        lines[row] = ",".join(cells)
        path.write_text("\n".join(lines[: data.draw(st.integers(1, len(lines)))]))
    loaded = Transitions.load(path)
    if loaded.benchmark is not None:
        make_physics(loaded.benchmark, **loaded.env_kwargs)


def checkpoint_case(data, scratch: Path) -> None:
    from gprl.search.checkpoint import checksum

    state = json.loads(CHECKPOINT.read_text())
    state = mutate_json(state, data)
    if isinstance(state, dict) and data.draw(st.booleans()):
        state["checksum"] = checksum(state)  # a deliberate edit, resealed: the content checks must hold
    path = scratch / "checkpoint.json"
    path.write_text(json.dumps(state))
    from gprl.search.checkpoint import read_checkpoint

    RUN.search.checkpoint_path = path
    RUN.restore(read_checkpoint(path))


CASES = {"front": front_case, "data": data_case, "checkpoint": checkpoint_case}
FILE_NAMES = {"front": "front.json", "data": "data.", "checkpoint": "checkpoint.json"}
ORIGINAL = None
CHECKPOINT = None
RUN = None


def prepare(category: str, scratch: Path) -> None:
    global ORIGINAL, CHECKPOINT, RUN
    import gprl

    if category == "data":
        ORIGINAL = gprl.collect_transitions("gprl/CartPole-v0", 60, seed=0, progress=False)
    if category == "checkpoint":
        from gprl.search.loop import SearchRun

        data = gprl.collect_transitions("gprl/MountainCar-v0", 300, seed=0, progress=False)
        model = gprl.MLPWorldModel(seed=0, max_epochs=1, progress=False).fit(data)
        CHECKPOINT = scratch / "original.json"
        search = gprl.GPRL(population_size=10, n_generations=1, n_start_states=5, checkpoint_path=CHECKPOINT,
                           progress=False).fit(model, data)
        RUN = SearchRun(search, model, data, None)


def main(argv: list[str]) -> int:
    category, n_cases, explore = argv[0], int(argv[1]), "--explore" in argv
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BOUND, MEMORY_BOUND))
    from gprl.cli.errors import INPUT_ERRORS

    counts = {"category": category, "cases": 0, "gprl_errors": 0, "loaded": 0, "other_exceptions": 0, "hangs": 0,
              "examples": [], "unnamed_errors": 0, "unnamed_examples": []}
    with tempfile.TemporaryDirectory() as directory:
        scratch = Path(directory)
        prepare(category, scratch)
        signal.signal(signal.SIGALRM, _alarm)

        @settings(max_examples=n_cases, derandomize=not explore, database=None, deadline=None,
                  suppress_health_check=list(HealthCheck))
        @given(st.data())
        def one(data):
            counts["cases"] += 1
            signal.alarm(CASE_SECONDS)
            try:
                CASES[category](data, scratch)
                counts["loaded"] += 1
            except Timeout:
                counts["hangs"] += 1
            except INPUT_ERRORS as error:
                if isinstance(error, MemoryError):
                    counts["other_exceptions"] += 1
                    counts["examples"].append("MemoryError")
                else:
                    counts["gprl_errors"] += 1
                    if FILE_NAMES[category] not in str(error):  # a message must say which file is wrong
                        counts["unnamed_errors"] += 1
                        if len(counts["unnamed_examples"]) < 8:
                            counts["unnamed_examples"].append(f"{type(error).__name__}: {str(error)[:160]}")
            except Exception as error:  # noqa: BLE001 - what the fuzzing is looking for
                counts["other_exceptions"] += 1
                if len(counts["examples"]) < 5:
                    counts["examples"].append(f"{type(error).__name__}: {str(error)[:200]}")
            finally:
                signal.alarm(0)

        one()
    counts["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    print(json.dumps(counts))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
