"""The Ray backend against a real local Ray cluster that the tests start (``ray start --head``).

What matters: a search on Ray gives exactly the local front whatever the number of workers,
it really ran on the actors (and a small generation did not), independent runs as Ray tasks
give the runs the local path gives, and gprl never imports Ray unless asked.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import gprl

# Ray >= 2.61 turns token authentication on for local clusters and refuses to start or join one
# without a token. These throwaway clusters listen on the loopback address only and run without
# one; the setting must be in place before Ray is imported (the actors inherit it).
os.environ.setdefault("RAY_AUTH_MODE", "disabled")
ray = pytest.importorskip("ray")
RAY = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray")


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="module")
def cluster_address():
    """A head node with 2 CPUs on localhost, joined by address as a user joins their cluster."""
    if RAY is None:
        pytest.skip("the ray command is not installed")
    port = _free_port()
    started = subprocess.run([RAY, "start", "--head", f"--port={port}", "--node-ip-address=127.0.0.1", "--num-cpus=2",
                              "--include-dashboard=false", "--disable-usage-stats"],
                             capture_output=True, text=True, timeout=120)
    assert started.returncode == 0, started.stderr[-2000:]
    address = f"127.0.0.1:{port}"
    yield address
    if ray.is_initialized():
        ray.shutdown()
    subprocess.run([RAY, "stop", "--force"], capture_output=True, timeout=120)


@pytest.fixture(scope="module")
def cart_pole():
    data = gprl.collect_transitions("gprl/CartPole-v0", 3000, seed=0, progress=False)
    model = gprl.MLPWorldModel(seed=0, max_epochs=5, progress=False).fit(data)
    return data, model


OPTIONS = dict(population_size=60, n_generations=3, n_start_states=100, start_states="data", seed=3, progress=False)


def test_a_search_on_ray_gives_the_local_front_with_any_number_of_workers(cluster_address, cart_pole) -> None:
    from gprl.distributed.ray_backend import RayBackend

    data, model = cart_pole
    local = gprl.GPRL(**OPTIONS).fit(model, data)
    backend = RayBackend(address=cluster_address, min_chunk_rollouts=500)
    for workers in (1, 2):
        backend.workers = workers
        remote = gprl.GPRL(**OPTIONS, backend=backend).fit(model, data)
        assert remote.fitness_stats_.n_offloaded > 0.9 * remote.fitness_stats_.n_evaluations  # on the actors
        assert remote.pareto_front_ == local.pareto_front_
        assert remote.history_["best_fitness"].tolist() == local.history_["best_fitness"].tolist()
        assert remote.fitness_stats_.n_rows_stepped == local.fitness_stats_.n_rows_stepped
    assert ray.is_initialized()  # a joined cluster is the user's: the backend leaves it running
    backend.close()


def test_a_generation_too_small_for_the_transfer_stays_local(cluster_address, cart_pole) -> None:
    from gprl.distributed.ray_backend import RayBackend

    data, model = cart_pole
    backend = RayBackend(address=cluster_address, workers=1)  # default: >= 20,000 rollouts per chunk
    small = gprl.GPRL(**{**OPTIONS, "population_size": 20, "n_start_states": 20, "n_generations": 1},
                      backend=backend).fit(model, data)
    assert small.fitness_stats_.n_offloaded == 0 and small.fitness_stats_.n_evaluations > 0


def test_independent_runs_as_ray_tasks_match_the_local_runs(cluster_address, cart_pole, tmp_path: Path) -> None:
    from gprl.cli import reproduce
    from gprl.distributed.ray_backend import RayBackend
    from gprl.settings import experiment_settings

    data, model = cart_pole
    shared = tmp_path / "shared"
    shared.mkdir()
    data.save(shared / "data.parquet")
    model.save(shared / "model")
    settings = experiment_settings("gprl/CartPole-v0", "smoke", seed=0)
    jobs = [(settings.replace(seed=seed).to_dict(), str(tmp_path / f"ray-seed{seed}"), str(shared)) for seed in (0, 1)]
    reproduce._map_on_backend(RayBackend(address=cluster_address), jobs, [], shared)
    reproduce._run_one((settings.replace(seed=1).to_dict(), str(tmp_path / "local-seed1"), str(shared)))
    fronts = [json.loads((tmp_path / name / "front.json").read_text()) for name in ("ray-seed1", "local-seed1")]
    assert fronts[0] == fronts[1]
    assert (tmp_path / "ray-seed0" / "front_real.csv").is_file()
    assert json.loads((tmp_path / "ray-seed0" / "front.json").read_text()) != fronts[0]  # its own seed


def test_gprl_never_imports_ray_unless_asked() -> None:
    code = ("import sys, gprl, gprl.search.loop, gprl.cli.commands, gprl.cli.run, gprl.cli.reproduce\n"
            "from gprl.distributed import resolve_backend\n"
            "from gprl.cli.main import build_parser\n"
            "build_parser().parse_args(['run', 'cart-pole', '--backend', 'local'])\n"
            "assert resolve_backend('local') is None\n"
            "assert 'ray' not in sys.modules, 'ray was imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_backend_options_are_checked() -> None:
    from gprl.distributed import resolve_backend
    from gprl.distributed.ray_backend import RayBackend

    with pytest.raises(ValueError, match="unknown backend 'dask'; choose one of local, ray"):
        resolve_backend("dask")
    with pytest.raises(ValueError, match="--address names a Ray cluster; give it with --backend ray"):
        resolve_backend("local", address="auto")
    with pytest.raises(ValueError, match="workers must be a positive int, got 0"):
        RayBackend(workers=0)
