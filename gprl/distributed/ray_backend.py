"""The Ray backend: a generation's rollouts on Ray actors, and independent runs as Ray tasks.

Connecting: ``RayBackend()`` joins the cluster that ``RAY_ADDRESS`` names or starts a local
instance with this machine's cores; ``RayBackend(address="auto")`` or ``"ray://host:10001"``
joins an existing (multi-node) cluster. A Ray instance the backend started is shut down by
:meth:`RayBackend.close`; one it joined is left running.

Each actor (and each run task) gets ``threads_per_worker`` cores and sets every thread pool
(torch, numba, OpenMP) to that many before torch loads, so that workers never oversubscribe
the cores -- on two cores that is what decides between a 2x speedup and a 10x slowdown
(:mod:`gprl.threads`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gprl.search.fitness import SHARE_COUNTERS
from gprl.threads import THREAD_VARIABLES

logger = logging.getLogger(__name__)

__all__ = ["RayBackend", "RayRolloutExecutor"]



class RayBackend:
    """Ray as gprl's backend (see the module docstring).

    Args:
        address: a cluster to join (``"auto"``, ``"ray://host:10001"``, ``"host:6379"``);
            None starts a local instance unless ``RAY_ADDRESS`` names one.
        workers: actors per search (default: the cluster's CPUs / ``threads_per_worker``).
        threads_per_worker: cores (and thread-pool size) of each actor or run task.
        min_chunk_rollouts: fewest (policy, start state) rollouts worth sending to an actor;
            a generation with fewer than this many per chunk is evaluated in this process.
        num_cpus: CPUs of a local instance this backend starts (default: all).
    """

    name = "ray"

    def __init__(self, address: str | None = None, *, workers: int | None = None, threads_per_worker: int = 1,
                 min_chunk_rollouts: int = 20_000, num_cpus: int | None = None) -> None:
        for label, value in (("workers", workers), ("threads_per_worker", threads_per_worker),
                             ("min_chunk_rollouts", min_chunk_rollouts), ("num_cpus", num_cpus)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"{label} must be a positive int, got {value!r}.")
        self.address = address
        self.workers = workers
        self.threads_per_worker = threads_per_worker
        self.min_chunk_rollouts = min_chunk_rollouts
        self.num_cpus = num_cpus
        self._started = False

    # ------------------------------------------------------------------ connection
    def connect(self) -> Any:
        """The ``ray`` module, initialised (joined or started once)."""
        try:
            import ray
        except ImportError:
            raise ImportError("the ray backend needs Ray: pip install 'gprl[ray]' (or pip install ray).") from None
        if not ray.is_initialized():
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address is not None:
                options["address"] = self.address
            elif self.num_cpus is not None:
                options["num_cpus"] = self.num_cpus
            started = time.perf_counter()
            ray.init(**options)
            self._started = self.address is None
            logger.info("ray: %s in %.1f s, %s CPUs", "joined" if self.address else "started",
                        time.perf_counter() - started, ray.cluster_resources().get("CPU"))
        return ray

    def close(self) -> None:
        """Shut down the Ray instance this backend started (a joined cluster keeps running)."""
        if self._started:
            import ray

            ray.shutdown()
            self._started = False

    def n_workers(self) -> int:
        """Actors per search: ``workers``, else as many as the cluster's CPUs allow."""
        if self.workers is not None:
            return self.workers
        cpus = int(self.connect().cluster_resources().get("CPU", 1))
        return max(1, cpus // self.threads_per_worker)

    def worker_options(self) -> dict[str, Any]:
        """Ray options of an actor or task: its cores, and thread pools of that size."""
        threads = str(self.threads_per_worker)
        return {"num_cpus": self.threads_per_worker,
                "runtime_env": {"env_vars": {name: threads for name in THREAD_VARIABLES}}}

    # ------------------------------------------------------------------ the two shapes of work
    def executor_for(self, fitness: Any) -> RayRolloutExecutor:
        """Actors holding replicas of ``fitness`` (a :class:`~gprl.search.fitness.ModelReturn`)."""
        return RayRolloutExecutor(self, fitness)

    def map(self, function: Callable[..., Any], jobs: Sequence[tuple[Any, ...]],
            shared: dict[str, Any] | None = None) -> list[Any]:
        """``function(*job, **shared)`` for every job as Ray tasks, in order; the values of
        ``shared`` go to the object store once and every task reads them from there."""
        ray = self.connect()
        shared_refs = {name: ray.put(value) for name, value in (shared or {}).items()}
        remote = ray.remote(**self.worker_options())(_call_with_shared)
        futures = [remote.remote(function, job, shared_refs) for job in jobs]
        return ray.get(futures)


def _call_with_shared(function: Callable[..., Any], job: tuple[Any, ...], shared_refs: dict[str, Any]) -> Any:
    import ray

    return function(*job, **{name: ray.get(ref) for name, ref in shared_refs.items()})


class RayRolloutExecutor:
    """A search's actors: each holds a cache-less replica of the fitness and rolls out chunks.

    Policies travel as their trees' prefix text (what checkpoints store, exact constants
    included) and are parsed against the primitive set on the actor.
    """

    def __init__(self, backend: RayBackend, fitness: Any) -> None:
        ray = backend.connect()
        self.backend = backend
        model, start_states, arguments = fitness.replica_arguments()
        refs = [ray.put(value) for value in (model, start_states, arguments)]
        actor_class = ray.remote(**backend.worker_options())(_RolloutWorker)
        started = time.perf_counter()
        self.actors = [actor_class.remote(*refs) for _ in range(backend.n_workers())]
        ray.get([actor.ready.remote() for actor in self.actors])
        self.seconds_to_start = time.perf_counter() - started
        self.n_remote_calls = 0
        logger.info("ray: %d rollout actors ready in %.1f s", len(self.actors), self.seconds_to_start)

    def n_chunks(self, n_policies: int, n_live_starts: int) -> int:
        """Chunks a batch is split into: two per actor (so a fast one takes more), at least
        ``min_chunk_rollouts`` rollouts each; 0: too small, evaluate locally."""
        return min(2 * len(self.actors), n_policies, n_policies * n_live_starts // self.backend.min_chunk_rollouts)

    def takes(self, n_policies: int, n_live_starts: int) -> bool:
        return self.n_chunks(n_policies, n_live_starts) >= 1

    def evaluate(self, policies: list[list[Any]], targets: np.ndarray,
                 n_live_starts: int) -> tuple[np.ndarray, dict[str, int]]:
        """Fitness of ``policies`` rolled out on the actors, in order, and the counters they added."""
        from ray.util import ActorPool

        bounds = np.linspace(0, len(policies), max(1, self.n_chunks(len(policies), n_live_starts)) + 1).astype(int)
        chunks = [([[str(tree) for tree in trees] for trees in policies[start:stop]], targets[start:stop])
                  for start, stop in zip(bounds[:-1], bounds[1:]) if stop > start]
        pool = ActorPool(self.actors)
        results = list(pool.map(lambda actor, chunk: actor.evaluate.remote(*chunk), chunks))
        self.n_remote_calls += len(chunks)
        counts = {name: sum(part[1][name] for part in results) for name in SHARE_COUNTERS}
        return np.concatenate([part[0] for part in results]), counts

    def close(self) -> None:
        import ray

        for actor in self.actors:
            ray.kill(actor)
        self.actors = []


class _RolloutWorker:
    """A Ray actor: one replica of the search's fitness."""

    def __init__(self, model: Any, start_states: Any, arguments: dict[str, Any]) -> None:
        from gprl.search.fitness import ModelReturn

        self.primitive_set = arguments["primitive_set"]
        self.fitness = ModelReturn(model, start_states, **arguments)

    def ready(self) -> bool:
        return True

    def evaluate(self, texts: list[list[str]], targets: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
        from gprl.gp.individual import tree_from_prefix_string

        policies = [[tree_from_prefix_string(text, self.primitive_set) for text in trees] for trees in texts]
        return self.fitness.evaluate_share(policies, targets)
