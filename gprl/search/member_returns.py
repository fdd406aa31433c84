"""Every front entry scored on each member of an ensemble world model.

A world model may expose ``members``: several models that fit the same data (e.g.
``gprl_plugins.ensemble``). The search optimises whatever the model's own ``step`` says (the
members' mean, say); afterwards each front entry is rolled out on every member alone, from
the same start states with the same horizon, discount and inputs, and the returns are kept
as the entry's ``member_returns``. Their spread says how much the entry's return rests on
dynamics the data do not pin down -- the paper's explanation of why a neural-network policy
loses more on the real plant than a short equation does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from gprl.front import ParetoFront
from gprl.search.fitness import ModelReturn

__all__ = ["member_return_table", "with_member_returns"]


def member_return_table(fitness: ModelReturn, members: Sequence[Any], individuals: Sequence[Sequence[Any]]) -> np.ndarray:
    """``(n_individuals, n_members)`` returns: each individual (a list of trees) on each member,
    scored exactly as ``fitness`` scores on its own model."""
    _, start_states, arguments = fitness.replica_arguments()
    columns = [ModelReturn(member, start_states, **arguments)([list(trees) for trees in individuals])
               for member in members]
    return np.stack(columns, axis=1)


def with_member_returns(front: ParetoFront, fitness: ModelReturn, members: Sequence[Any]) -> ParetoFront:
    """``front`` with every entry's ``member_returns`` set (entries without trees are left as they are)."""
    scored = [index for index, entry in enumerate(front.entries) if entry.trees]
    if not scored or not members:
        return front
    table = member_return_table(fitness, members, [front.entries[index].trees for index in scored])
    entries = list(front.entries)
    for row, index in zip(table, scored):
        entries[index] = dataclasses.replace(entries[index], member_returns=tuple(float(value) for value in row))
    return dataclasses.replace(front, entries=tuple(entries))
