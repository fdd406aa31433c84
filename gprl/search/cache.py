"""A bounded memo of model returns, keyed by a policy's canonical expression.

GP populations are full of duplicates: reproduction copies individuals unchanged and
crossover often rebuilds expressions that existed generations ago. Rolling out a policy
costs T world-model steps on every start state, so looking its return up instead is the
cheapest speed-up there is. The key is the simplified expression, so ``x + 0`` and ``x``
share one entry.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Hashable
from typing import Any


class FitnessCache:
    """Least-recently-used map from a policy key to its fitness, with hit/miss counters.

    Args:
        max_size: entries kept; the least recently used one is dropped beyond it.
    """

    def __init__(self, max_size: int = 100_000) -> None:
        if not isinstance(max_size, int) or max_size < 1:
            raise ValueError(f"max_size must be a positive int, got {max_size!r}.")
        self.max_size = max_size
        self.hits = 0
        self.misses = 0
        self._entries: OrderedDict[Hashable, float] = OrderedDict()

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._entries

    def get(self, key: Hashable) -> float | None:
        """Return the stored fitness (counting a hit) or ``None`` (counting a miss)."""
        value = self._entries.get(key)
        if value is None:
            self.misses += 1
            return None
        self._entries.move_to_end(key)
        self.hits += 1
        return value

    def put(self, key: Hashable, fitness: float) -> None:
        """Store ``fitness`` under ``key``, evicting the least recently used entry if full."""
        self._entries[key] = float(fitness)
        self._entries.move_to_end(key)
        while len(self._entries) > self.max_size:
            self._entries.popitem(last=False)

    def clear(self) -> None:
        """Forget every entry and reset the counters (e.g. after the world model changed)."""
        self._entries.clear()
        self.hits = 0
        self.misses = 0

    def state_dict(self) -> dict[str, Any]:
        """Everything a checkpoint needs, as plain JSON-friendly values (oldest entry first)."""
        return {
            "max_size": self.max_size,
            "hits": self.hits,
            "misses": self.misses,
            "entries": [[key, value] for key, value in self._entries.items()],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (replacing the current entries)."""
        missing = {"max_size", "hits", "misses", "entries"} - set(state)
        if missing:
            raise ValueError(
                f"cache state lacks {', '.join(sorted(missing))}; pass what FitnessCache.state_dict() returned."
            )
        self.max_size = int(state["max_size"])
        self.hits = int(state["hits"])
        self.misses = int(state["misses"])
        self._entries = OrderedDict(
            (key if isinstance(key, Hashable) else tuple(key), float(value)) for key, value in state["entries"]
        )
        while len(self._entries) > self.max_size:
            self._entries.popitem(last=False)

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> FitnessCache:
        """Build a cache from a checkpoint's :meth:`state_dict`."""
        cache = cls(max_size=int(state.get("max_size", 100_000)))
        cache.load_state_dict(state)
        return cache
