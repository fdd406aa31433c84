"""Where the work runs: in this process (the default) or on a Ray cluster.

gprl's expensive work comes in two shapes, and Ray (an engine many teams already operate)
takes both:

* within one search, a generation's distinct individuals are rolled out on the world model
  in one batch; :class:`RayBackend` splits the batch into chunks for Ray actors that each hold
  a replica of the fitness (model, start states, settings) and returns exactly the values
  the local evaluation gives (each rollout is computed row by row in a fixed order, so the
  split does not matter) -- a generation too small to pay for the transfer stays local;
* independent runs (``gprl reproduce``) become Ray tasks, with the shared data set and world
  model put in Ray's object store once.

``import gprl`` never imports Ray; only asking for the ``"ray"`` backend does.
"""

from __future__ import annotations

from typing import Any

__all__ = ["BACKENDS", "resolve_backend"]

BACKENDS = ("local", "ray")


def resolve_backend(backend: Any, *, address: str | None = None) -> Any:
    """``None`` for ``"local"``, a :class:`~gprl.distributed.ray_backend.RayBackend` for ``"ray"``
    (connecting to ``address``, else starting a local Ray instance), or a backend object as given."""
    if backend is None or backend == "local":
        if address is not None:
            raise ValueError("--address names a Ray cluster; give it with --backend ray.")
        return None
    if backend == "ray":
        from gprl.distributed.ray_backend import RayBackend

        return RayBackend(address=address)
    if isinstance(backend, str):
        raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}.")
    if not callable(getattr(backend, "executor_for", None)):
        raise TypeError(f"a backend needs executor_for(fitness); got {type(backend).__name__}.")
    return backend
